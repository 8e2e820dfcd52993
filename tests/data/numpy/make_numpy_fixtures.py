#!/usr/bin/env python3
"""Writes the NumPy-made fixtures in this folder (run with Debian's python3-numpy 1.24).
Values follow simple formulas so the C++ tests can recompute them."""
from pathlib import Path

import numpy as np

here = Path(__file__).parent
np.save(here / "f8_c.npy", np.arange(12, dtype=np.float64).reshape(3, 4) / 4.0)
np.save(here / "f4_fortran.npy", np.asfortranarray(np.arange(24, dtype=np.float32).reshape(2, 3, 4) - 5))
np.save(here / "i4_big_endian.npy", (np.arange(6, dtype=np.int32) * -1000).astype(">i4").reshape(2, 3))
np.save(here / "b1.npy", np.array([[True, False, True], [False, False, True]]))
np.save(here / "u2.npy", np.arange(5, dtype=np.uint16) * 1000)
np.save(here / "i8.npy", np.array([-(2 ** 40), 0, 2 ** 40], dtype=np.int64))
np.save(here / "f2.npy", np.array([0.5, -2.0, 65504.0, 1e-3], dtype=np.float16))
np.save(here / "scalar.npy", np.float64(6371008.8))
with open(here / "v2_header.npy", "wb") as f:
    np.lib.format.write_array(f, np.arange(4, dtype=np.int16), version=(2, 0))
arrays = dict(a=np.arange(12, dtype=np.float64).reshape(3, 4) / 4.0, mask=np.eye(3, dtype=bool),
              k=np.array([[1286.56, 0, 959.5], [0, 1286.56, 539.5], [0, 0, 1]], dtype=np.float32),
              big=np.linspace(0, 1, 20000).reshape(100, 200))
np.savez(here / "savez.npz", **arrays)
np.savez_compressed(here / "savez_compressed.npz", **arrays)
