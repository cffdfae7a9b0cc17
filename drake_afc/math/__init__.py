"""The pydrake-free math of the controllers: the decomposition, the fuzzy rule bases, the control and update laws
(numpy references and, in compiled_law, the numba kernels tested against them), the force loop, the plan, the
faults' pure helpers. Nothing here imports pydrake or the layers above (tests/test_layering.py)."""
