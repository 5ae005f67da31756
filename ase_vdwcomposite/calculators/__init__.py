"""ASE plumbing: scene geometry, pair sums, Hessian assembly, terms and the Calculator."""
