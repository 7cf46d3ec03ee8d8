"""Where JIT time goes: seconds per jitted function, from ``jax.monitoring``'s compile events.

JAX reports, per jitted function name, the seconds spent tracing it to a jaxpr (``trace``), lowering that to
StableHLO (``lower``) and compiling the HLO with XLA (``compile``; a persistent-cache hit is counted here too:
the seconds of reading the executable back) and, per persistent-cache lookup, a request and whether it hit. A
:class:`CompileLog` collects them while it is active::

    with CompileLog() as log:
        train(...)
    log.seconds("compile")          # {fun_name: s}
    log.count("compile", "loss_fn")  # XLA compiles (or cache reads) of that function
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

import jax

_PHASES = {"/jax/core/compile/jaxpr_trace_duration": "trace",
           "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
           "/jax/core/compile/backend_compile_duration": "compile"}
_CACHE = {"/jax/compilation_cache/cache_hits": "hits", "/jax/compilation_cache/compile_requests_use_cache": "requests"}
_ACTIVE: list[CompileLog] = []
_REGISTERED = False


@dataclass
class CompileLog:
    """``events[phase]`` = list of ``(fun_name, seconds)``; ``cache`` = persistent-cache ``requests`` (compiles
    that looked the cache up) and ``hits``."""

    events: dict[str, list[tuple[str, float]]] = field(default_factory=lambda: defaultdict(list))
    cache: dict[str, int] = field(default_factory=lambda: {"requests": 0, "hits": 0})

    def __enter__(self) -> CompileLog:
        _register()
        _ACTIVE.append(self)
        return self

    def __exit__(self, *exc) -> None:
        _ACTIVE.remove(self)

    def seconds(self, phase: str = "compile") -> dict[str, float]:
        """Total seconds per function name in ``phase`` (``trace``, ``lower`` or ``compile``)."""
        out: dict[str, float] = defaultdict(float)
        for name, s in self.events[phase]:
            out[name] += s
        return dict(out)

    def count(self, phase: str = "compile", name: str | None = None) -> int:
        """Number of ``phase`` events (of function ``name``, or of all)."""
        return sum(1 for n, _ in self.events[phase] if name is None or n == name)

    def total(self, phase: str = "compile") -> float:
        return sum(s for _, s in self.events[phase])


def _on_duration(event: str, duration: float, **kw) -> None:
    phase = _PHASES.get(event)
    if phase is not None:
        for log in _ACTIVE:
            log.events[phase].append((str(kw.get("fun_name", "?")), float(duration)))


def _on_event(event: str, **kw) -> None:
    key = _CACHE.get(event)
    if key is not None:
        for log in _ACTIVE:
            log.cache[key] += 1


def _register() -> None:
    global _REGISTERED
    if not _REGISTERED:  # jax.monitoring listeners cannot be removed: one pair for the process
        jax.monitoring.register_event_duration_secs_listener(_on_duration)
        jax.monitoring.register_event_listener(_on_event)
        _REGISTERED = True
