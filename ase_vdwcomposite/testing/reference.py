"""Reference values in arbitrary precision (mpmath, a test extra): the check of the effective
resistances of :mod:`ase_vdwcomposite.analysis.resistance`."""


def mp_resistances(n, a, b, g, dps=100):
    """All-pairs effective resistances with mpmath (``dps`` digits) of the network of ``n``
    nodes and edges ``a``–``b`` of conductances ``g``: R_ij = G_ii + G_jj − 2 G_ij, G the
    inverse of the Laplacian grounded at node 0 (one connected network)."""
    import mpmath as mp
    with mp.workdps(dps):
        L = mp.zeros(n, n)
        for x, y, w in zip(a, b, g):
            if x != y:
                w = mp.mpf(float(w))
                L[x, y] -= w
                L[y, x] -= w
                L[x, x] += w
                L[y, y] += w
        G = L[1:, 1:] ** -1

        def green(i, j):
            return mp.mpf(0) if i == 0 or j == 0 else G[i - 1, j - 1]

        return [[green(i, i) + green(j, j) - 2 * green(i, j) for j in range(n)]
                for i in range(n)]
