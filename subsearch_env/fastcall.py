"""Calls of a compiled kernel that skip numba's per-call type dispatch.

Numba types every argument of every call to pick the compiled overload. Arrays and scalars
are typed in C (tens of nanoseconds), but a NamedTuple of arrays (the core's
:class:`~subsearch_env.types.SearchState`, :class:`~subsearch_env.types.EpisodeConstants`,
...) is typed in Python, field by field: a few microseconds per tuple, about a fifth of a
single environment's step. A :class:`FastCall` dispatches its first call as numba does
and then calls the overload that numba picked directly.

The contract: every call passes arguments of the types of the first call (the same
dtypes, ranks, layouts and writeability, tuples of the same field types). The core's call
sites hold by construction: their tuples are built from arrays the core owns and never
rebinds, or from fresh arrays made the same way every step. Set :attr:`FastCall.check`
(the tests do) to type every call and raise on a mismatch instead of trusting it.
"""

from __future__ import annotations

from typing import Any


class FastCall:
    """``FastCall(kernel)(*args)`` is ``kernel(*args)`` for a numba dispatcher ``kernel``,
    without the type dispatch after the first call (module docstring)."""

    #: Type every call and raise TypeError when it differs from the first (tests).
    check = False

    __slots__ = ("kernel", "_entry", "_types")

    def __init__(self, kernel: Any) -> None:
        self.kernel = kernel
        self._entry = None
        self._types: tuple | None = None

    def __reduce__(self):
        """Pickled as the kernel alone: the copy binds its overload at its first call (a
        compiled entry point cannot be pickled)."""
        return FastCall, (self.kernel,)

    def _typeof(self, args: tuple) -> tuple:
        return tuple(self.kernel.typeof_pyval(a) for a in args)

    def __call__(self, *args: Any) -> Any:
        entry = self._entry
        if entry is None:
            result = self.kernel(*args)  # compiles or picks the overload
            self._types = self._typeof(args)
            self._entry = self.kernel.overloads[self._types].entry_point
            return result
        if FastCall.check and self._typeof(args) != self._types:
            raise TypeError(
                f"{self.kernel.__name__}: arguments {self._typeof(args)} differ from the "
                f"types of the first call {self._types}"
            )
        return entry(*args)
