"""The C backend: a plan's generated functions and the integration loop as C, compiled with the
machine's C compiler, cached, and loaded with ctypes (issue 14).

- `emit`: `native_source(system)` is the C of a compiled system's gf_rhs, gf_signals and
  gf_mode_check (static functions written from the plan's walk, gflow.codegen.walk, and the
  blocks' kernels rendered by gflow.codegen.c: the arithmetic of the Python path, statement for
  statement) with the sizes of their arrays, or a Refusal naming the blocks without a C form;
- `build`: the compiler (CC, else cc, gcc, clang), `load(source)`: compiled once, cached by a
  hash of the source and the compiler in the user's cache directory, loaded with ctypes;
- `loop`, `segment` (and the batch's loop): the integration loop appended to the functions, and
  the Python that chooses the backend and drives the loop between events.
"""
