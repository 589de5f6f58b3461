"""gflow's block library: one module per family; each block type is one class (see gflow.block).

The folder sits at the top of the repository and installs as `gflow.blocks` (pyproject's
package-dir), so no top-level `blocks` package collides with another of that name.
"""

if __name__ != "gflow.blocks":
    raise ImportError(f"the block library is gflow.blocks; import that, not {__name__!r}")
