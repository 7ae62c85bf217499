"""Numba options in one place (STUMPY style).

``fastmath`` is restricted to the flags that keep NaN/inf semantics, so blow-up detection (which relies on
non-finite values comparing false) keeps working.
"""
FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}
NJIT = dict(cache=True, fastmath=FASTMATH, error_model="numpy")
NJIT_PARALLEL = dict(cache=True, fastmath=FASTMATH, error_model="numpy", parallel=True)

# Threading layer: OpenMP launches a parallel region in ~2 us here, numba's default fallback 'workqueue' in
# ~200 us (measured; with 4 launches per step that would dominate a 5,000-particle step). Prefer omp, then
# tbb, then workqueue, unless the user chose a layer explicitly.
import os as _os

import numba as _numba

if "NUMBA_THREADING_LAYER" not in _os.environ:
    _numba.config.THREADING_LAYER_PRIORITY = ["omp", "tbb", "workqueue"]
# GNU OpenMP lets idle threads spin 300,000 times (~0.1 ms) and then sleep; a neighbour-list rebuild (a few ms of
# serial NumPy between parallel regions) puts them to sleep every ~10 steps and waking them costs more than it
# saves. Spin ~10 ms instead (measured +5% on 2 threads); they still sleep when the engine idles. Read when
# libgomp loads (the first parallel kernel), so it must be set here; a user's setting wins.
_os.environ.setdefault("GOMP_SPINCOUNT", "10000000")

# Numba's on-disk cache is invalidated per source file only: a kernel in forces.py that inlined a helper of
# walls.py keeps the old helper after walls.py changes. Key the cache folder on the sources of the whole
# engine instead, so any edit recompiles everything once (unless the user set NUMBA_CACHE_DIR).
if "NUMBA_CACHE_DIR" not in _os.environ:
    import hashlib as _hashlib
    from pathlib import Path as _Path

    _h = _hashlib.sha256()
    for _f in sorted(_Path(__file__).resolve().parent.glob("*.py")):
        _h.update(_f.name.encode())
        _h.update(_f.read_bytes())
    _numba.config.CACHE_DIR = str(_Path(_os.environ.get("XDG_CACHE_HOME", _Path.home() / ".cache"))
                                  / "hopper-workbench" / f"numba-{_h.hexdigest()[:16]}")
