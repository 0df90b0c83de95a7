"""The numba marcher's depth layers (:mod:`lfnet.render.layers` states the rules): each ray keeps at most ``K``
closed segments in ``lay [K + 1, N_LAYER_FIELDS]`` (premultiplied colour, opacity, visible weight, the local weights'
sum of 1/z, near and far eye depth); a new one past ``K`` merges the adjacent pair that costs least, and at the
end of the ray segments fainter than ``lmin`` fold into their nearest neighbour. Inlined into the marching loop
(:mod:`lfnet.render.numba_marcher`); :mod:`lfnet.render.torch_layers` is the torch path's tracker.
"""

from __future__ import annotations

import math

import numba

__all__ = ["N_LAYER_FIELDS", "layer_close", "layer_finish", "layer_merge", "merge_cheapest"]

# a segment's fields in lay[r, slot, :]
_LR, _LG, _LB, _LA, _LGW, _LS, _LZN, _LZF = range(8)
N_LAYER_FIELDS = 8


@numba.njit(cache=True, fastmath={"contract", "arcp", "nsz", "afn"}, error_model="numpy", inline="always")
def layer_merge(lay, i, n):
    """Merge segment ``i + 1`` into segment ``i`` (front over back: exact), shift the rest forward; returns n − 1."""
    ta = 1.0 - lay[i, _LA]
    lay[i, _LR] += ta * lay[i + 1, _LR]
    lay[i, _LG] += ta * lay[i + 1, _LG]
    lay[i, _LB] += ta * lay[i + 1, _LB]
    lay[i, _LS] += ta * lay[i + 1, _LS]  # local weights of the back segment, seen through the front one
    lay[i, _LA] = 1.0 - ta * (1.0 - lay[i + 1, _LA])
    lay[i, _LGW] += lay[i + 1, _LGW]
    lay[i, _LZF] = lay[i + 1, _LZF]
    for j in range(i + 1, n - 1):
        for f in range(N_LAYER_FIELDS):
            lay[j, f] = lay[j + 1, f]
    return n - 1


@numba.njit(cache=True, fastmath={"contract", "arcp", "nsz", "afn"}, error_model="numpy", inline="always")
def mean_invz(lay, i):
    a = lay[i, _LA]
    return lay[i, _LS] / a if a > 0.0 else 0.5 / lay[i, _LZN] + 0.5 / lay[i, _LZF]


@numba.njit(cache=True, fastmath={"contract", "arcp", "nsz", "afn"}, error_model="numpy", inline="always")
def merge_cheapest(lay, n):
    """Merge the adjacent pair whose union costs least (Ward: visible weights × squared gap of mean 1/z)."""
    best = 0
    best_cost = math.inf
    for i in range(n - 1):
        wi = lay[i, _LGW]
        wj = lay[i + 1, _LGW]
        gap = mean_invz(lay, i) - mean_invz(lay, i + 1)
        cost = wi * wj / max(wi + wj, 1e-30) * gap * gap
        if cost < best_cost:
            best_cost = cost
            best = i
    return layer_merge(lay, best, n)


@numba.njit(cache=True, fastmath={"contract", "arcp", "nsz", "afn"}, error_model="numpy", inline="always")
def layer_close(lay, n, r_, g_, b_, a_, gw, s_, zn, zf):
    """Store the open segment in slot ``n`` (``lay`` has ``K + 1`` slots); keep at most K closed ones."""
    lay[n, _LR] = r_
    lay[n, _LG] = g_
    lay[n, _LB] = b_
    lay[n, _LA] = a_
    lay[n, _LGW] = gw
    lay[n, _LS] = s_
    lay[n, _LZN] = zn
    lay[n, _LZF] = zf
    n += 1
    if n == lay.shape[0]:
        n = merge_cheapest(lay, n)
    return n


@numba.njit(cache=True, fastmath={"contract", "arcp", "nsz", "afn"}, error_model="numpy", inline="always")
def layer_finish(lay, n, lmin):
    """Fold segments of opacity below ``lmin`` into the neighbour nearest in 1/z (a faint wisp in front of a
    surface is not worth a layer); returns the number of layers."""
    i = 0
    while i < n and n > 1:
        if lay[i, _LA] >= lmin:
            i += 1
            continue
        if i == 0:
            front = False
        elif i == n - 1:
            front = True
        else:
            m = mean_invz(lay, i)
            front = abs(mean_invz(lay, i - 1) - m) <= abs(mean_invz(lay, i + 1) - m)
        if front:
            n = layer_merge(lay, i - 1, n)
            i -= 1
        else:
            n = layer_merge(lay, i, n)
    return n
