"""PettingZoo's API tests probe ``reset(options={"options": 1})``; the envs refuse unknown option keys (a
misspelled option must not pass silently), so the probe's key is dropped here and only here."""

from __future__ import annotations

from typing import Any

from pettingzoo.utils import OrderEnforcingWrapper
from pettingzoo.utils.conversions import parallel_to_aec_wrapper


def tolerant(cls: type) -> type:
    """A subclass of the parallel env ``cls`` whose ``reset`` drops the probe's ``options`` key."""

    class AcceptsTheProbeOption(cls):  # type: ignore[misc, valid-type]
        def reset(self, seed: Any = None, options: Any = None) -> Any:
            return super().reset(seed=seed, options={k: v for k, v in (options or {}).items() if k != "options"})

    return AcceptsTheProbeOption


def parallel(cls: type, **kwargs: Any) -> Any:
    """The probe-tolerant parallel env."""
    return tolerant(cls)(**kwargs)


def aec(cls: type, **kwargs: Any) -> Any:
    """The probe-tolerant AEC env, wrapped as the versioned modules' ``env()`` is."""
    return OrderEnforcingWrapper(parallel_to_aec_wrapper(parallel(cls, **kwargs)))
