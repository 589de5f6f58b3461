"""One block arithmetic, written once as kernel statements, rendered for each way a run computes.

- `form`: the expression form: the statements a kernel may hold (a restricted Python subset,
  parsed with `ast` and checked), the Kernel that carries them, and the names they use;
- `literals`: the writers a block's `kernel(p, w)` writes its parameter values with;
- `python_floats`: the statements on Python floats, pasted into a single run's functions;
- `numpy`: the statements on numpy arrays, for a batch of variants and a block's methods;
- `linear`: a linear block's statements from its (A, B, C, D);
- `derive`: a block's output, derivative and modes methods made from its numpy rendering;
- `c`: the statements as C (double on the host, float on the AVR);
- `walk`: what each of a plan's generated functions computes, block by block (Python and C alike).

A renderer is a function `render(statement, names) -> str` over the checked statements of
`form`; a third one (C: double on the host, float32 on the AVR) needs no change to any block.
"""
