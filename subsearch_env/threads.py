"""Threads of the compiled kernels: which threading layer numba uses, and how many threads.

The drift integrator and, for batches, the belief kernels are ``parallel=True`` numba
kernels. Each call waits for all of its threads, so the way idle threads wait and how work
is handed out decides what happens when another process keeps a core busy (a training
run, ``SubprocVecEnv`` workers, a second experiment: the normal case in RL work). Measured
on a 2-core machine (``benchmarks/README.md``): numba's default layer on Linux, GNU
OpenMP, spins its idle threads and hands out fixed shares of the work, and with one core
busy its calls ran up to 20x slower than one thread; Intel TBB (work stealing: the calling
thread takes the share of a thread that is descheduled) and numba's own ``workqueue``
(idle threads sleep) do not collapse.

So, at import, unless the user chose a layer (``NUMBA_THREADING_LAYER`` or
``NUMBA_THREADING_LAYER_PRIORITY`` in the environment, or ``numba.config`` changed before)
or numba already started one, :func:`configure` makes numba prefer ``tbb``, then
``workqueue``, then ``omp``. TBB comes from the ``tbb`` wheel (a dependency on Linux
x86-64), which installs ``libtbb.so.12`` under the environment's ``lib/`` where the dynamic
loader does not look; :func:`configure` loads it from there first, so no
``LD_LIBRARY_PATH`` is needed. TBB is both thread- and fork-safe; ``workqueue`` is
fork-safe but must not run kernels from two Python threads at once.

Thread count: every thread numba has (``NUMBA_NUM_THREADS``), capped by the environment
variable ``SUBSEARCH_THREADS`` (e.g. ``SUBSEARCH_THREADS=1``: every kernel on the calling
thread), or per object by ``threads=`` on the environments and
:func:`subsearch_env.drift.simulate`. Calls too small to pay for a second thread (one
environment's belief, a 1,000-particle cloud) run on one thread whatever the setting.
Results never depend on the thread count or the layer.
"""

from __future__ import annotations

import ctypes
import functools
import numbers
import os
import sys

import numba

ENV_VAR = "SUBSEARCH_THREADS"
"""Environment variable: the most threads a kernel of this package uses (an integer >= 1)."""

PRIORITY = ["tbb", "workqueue", "omp"]
"""The threading layers in the order :func:`configure` makes numba try them."""

_state = {"configured": False, "tbb_path": None}


def _tbb_library() -> str | None:
    """Path of ``libtbb.so.12`` installed by the ``tbb`` wheel, or None."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        from importlib.metadata import PackageNotFoundError, distribution

        files = distribution("tbb").files or []
    except (ImportError, PackageNotFoundError):
        return None
    for f in files:
        if f.name == "libtbb.so.12":
            path = os.path.normpath(str(f.locate()))
            if os.path.exists(path):
                return path
    return None


def _layer_started() -> bool:
    from numba.np.ufunc import parallel

    return bool(parallel._is_initialized)


def configure() -> None:
    """Make numba prefer TBB (loaded from the ``tbb`` wheel), then ``workqueue``, unless
    the user chose a threading layer or one is already running. Idempotent."""
    if _state["configured"]:
        return
    _state["configured"] = True
    if (
        "NUMBA_THREADING_LAYER" in os.environ
        or "NUMBA_THREADING_LAYER_PRIORITY" in os.environ
        or str(numba.config.THREADING_LAYER).lower() != "default"
        or list(numba.config.THREADING_LAYER_PRIORITY) != ["tbb", "omp", "workqueue"]
        or _layer_started()
    ):
        return
    path = _tbb_library()
    if path is not None:
        try:  # numba then finds it by its soname (libtbb.so.12) and loads its tbb layer
            ctypes.CDLL(path, mode=ctypes.RTLD_GLOBAL)
            _state["tbb_path"] = path
        except OSError:
            pass
    numba.config.THREADING_LAYER_PRIORITY = list(PRIORITY)


def _parse(value, what: str) -> int | None:
    """An integer >= 1, or None; ``what`` names the setting in the ValueError. Text only
    from the environment variable."""
    if value is None or (isinstance(value, str) and value.strip() == "" and what == ENV_VAR):
        return None
    n = 0
    if isinstance(value, str) and what == ENV_VAR:
        n = int(value) if value.strip().isdigit() else 0
    elif isinstance(value, numbers.Integral) and not isinstance(value, bool):
        n = int(value)
    if n < 1:
        raise ValueError(f"{what}={value!r}: expected an integer >= 1 (threads) or None")
    return n


def _count_functions():
    """numba's get and set of the calling thread's count. Once the layer has started, its
    C functions themselves (kept after the first look): the public
    ``numba.get_num_threads``/``set_num_threads`` take a process-wide ``multiprocessing``
    lock on every call, most of the cost of a :func:`limit` (paid at every small drift
    call of a single env's step). Before, or if numba renames them, the public ones (which
    also start the layer)."""
    fast = _state.get("counts")
    if fast is not None:
        return fast
    from numba.np.ufunc import parallel

    if parallel._is_initialized:
        get = getattr(parallel, "_get_num_threads", None)
        put = getattr(parallel, "_set_num_threads", None)
        if get is not None and put is not None:
            _state["counts"] = (get, put)
            return get, put
    return numba.get_num_threads, numba.set_num_threads


def default_threads() -> int:
    """Threads a kernel may use when no ``threads=`` is given: numba's count for the
    calling thread, capped by ``SUBSEARCH_THREADS``."""
    n = _count_functions()[0]()
    cap = _parse(os.environ.get(ENV_VAR), ENV_VAR)
    return n if cap is None else min(n, cap)


def check_threads(threads) -> int | None:
    """Validate a ``threads=`` argument (None: the default); a ValueError naming it."""
    return _parse(threads, "threads")


def resolve(threads: int | None) -> int:
    """Threads for a call: ``threads`` (capped by numba's count), else the default."""
    if threads is None:
        return default_threads()
    return max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS))


class limit:  # noqa: N801 (used as a function: ``with limit(n) as count``)
    """Context: the body's kernels run on at most ``resolve(threads)`` threads (numba's
    count is per calling thread; restored on exit). ``as`` gives the count. A class rather
    than a generator context: it wraps every small drift call, where microseconds count."""

    __slots__ = ("count", "_before", "_put")

    def __init__(self, threads: int | None) -> None:
        self.count = resolve(threads)

    def __enter__(self) -> int:
        get, put = _count_functions()
        self._before = before = get()
        self._put = put if self.count != before else None
        if self._put is not None:
            put(self.count)
        return self.count

    def __exit__(self, *exc) -> None:
        if self._put is not None:
            self._put(self._before)


def honour(method):
    """Decorator of a method of a :class:`~subsearch_env.core.SearchCore`: its kernels run
    under :func:`limit` when ``threads`` is between 2 and numba's count. (None: nothing to
    change; 1: the core picked its serial belief kernels and its drift model limits
    itself, so the per-call cost of changing numba's count is saved.)"""

    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        t = self.threads
        if t is None or t == 1 or t >= numba.config.NUMBA_NUM_THREADS:
            return method(self, *args, **kwargs)
        with limit(self.threads):
            return method(self, *args, **kwargs)

    return wrapper


def info() -> dict:
    """The threading layer numba uses (None before the first parallel call), the
    ``SUBSEARCH_THREADS`` cap, the default count and where TBB was loaded from."""
    try:
        layer = numba.threading_layer() if _layer_started() else None
    except ValueError:
        layer = None
    return {
        "layer": layer,
        "priority": list(numba.config.THREADING_LAYER_PRIORITY),
        ENV_VAR: os.environ.get(ENV_VAR),
        "default_threads": default_threads(),
        "tbb_library": _state["tbb_path"],
    }
