"""Pure pair math (numba kernels): the Everaers potential and cutoffs."""
