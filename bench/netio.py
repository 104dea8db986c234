"""The network exchange file of the benchmarks: one .npz with pos (N, 3), fiberOffsets (N_F+1),
cellSize (3), D, KS, KB, KI (and mass), read by validation/yade_native.py --input."""
import numpy as np


def writeNetworkNpz(net, path):
    """Write `net` (orthorhombic cell) to `path` (.npz). Positions are unwrapped, as in the net."""
    h = np.array(net.hSize, dtype=float).reshape(3, 3)
    if np.any(np.abs(h - np.diag(np.diag(h))) > 1e-14 * np.abs(h).max()):
        raise ValueError("writeNetworkNpz: the npz format holds an orthorhombic cell only; hSize=%s" % h.tolist())
    np.savez(path, pos=np.array(net.pos, dtype=float), fiberOffsets=np.array(net.fiberOffsets, dtype=np.int64),
             cellSize=np.diag(h).copy(), D=float(net.D), KS=float(net.KS), KB=float(net.KB), KI=float(net.KI),
             mass=float(net.mass))
    return path


def readNetworkNpz(path):
    """The dict of arrays written by writeNetworkNpz."""
    with np.load(path) as z:
        return {k: z[k] for k in z.files}
