"""The game expert's human side as a batched human model, so that RL can train beside the game human itself.

The learned humans of :mod:`hrc_env.humans` stand in for the game human at network speed, but they are
different partners: the expert's own robot reaches the goal far less often beside them than beside the game
human (``results/human/fidelity.md``). :class:`GameHuman` drives each sub-environment's human with a
:class:`~experts.expert.GNEExpert` of its own (``players="human"``): the same receding-horizon game as the
``"expert"`` human of :mod:`training.episodes`, warm-started from that sub-environment's previous step and reset
when its episode restarts. It costs one game solve per sub-environment and step (milliseconds, against
microseconds for a learned human), so a training mix gives it a small block of the batch
(:class:`hrc_env.humans.MixedHuman`), and ``workers`` spreads the solves over processes.

Without a deadline (the default) each sub-environment's human actions depend only on its own observations
since its episode began (the warm starts carry the previous steps), whatever the number of workers, so a run is
as reproducible as with the other models. The experts, warm starts included, pickle with the env (training
checkpoints), from the workers too. The workers are started with ``spawn``, which re-imports the main module:
a script that uses them needs the ``if __name__ == "__main__":`` guard (console scripts and pytest have it).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import signal
import traceback
from typing import Any

import numpy as np

from hrc_env.config import TaskConfig
from hrc_env.humans import BatchHuman

__all__ = ["COUNTS", "GameHuman", "HumanBlock"]

COUNTS = ("steps", "solves", "failures", "fallbacks", "unrecovered")
"""The :class:`~experts.expert_stats.ExpertStats` counts that :meth:`GameHuman.stats` sums."""


def _counts(expert: Any) -> dict[str, int]:
    stats = expert.stats
    return {key: len(stats.solve_times) if key == "solves" else getattr(stats, key) for key in COUNTS}


class HumanBlock:
    """The experts of a contiguous block of sub-environments, in one process.

    Args:
        experts: One :class:`~experts.expert.GNEExpert` (``players="human"``) per sub-environment.
    """

    def __init__(self, experts: list[Any]) -> None:
        self.experts = experts
        self.totals = dict.fromkeys(COUNTS, 0)

    def reset(self, mask: np.ndarray) -> None:
        """Forget the masked experts' warm starts; fold their statistics into the totals and clear them."""
        for i in np.flatnonzero(mask):
            expert = self.experts[i]
            expert.reset()
            for key, value in _counts(expert).items():
                self.totals[key] += value
            expert.stats.clear()  # a long run keeps no per-solve lists

    def act(self, obs: np.ndarray) -> np.ndarray:
        """The ``(b, 2)`` actions of the block's ``(b, n_obs)`` human observations."""
        out = np.empty((len(obs), 2))
        for i, (expert, row) in enumerate(zip(self.experts, obs, strict=True)):
            out[i] = expert.act(row)
        return out

    def stats(self) -> dict[str, int]:
        """The totals plus the counts of the episodes still running."""
        totals = dict(self.totals)
        for expert in self.experts:
            for key, value in _counts(expert).items():
                totals[key] += value
        return totals


def _serve(connection: Any, block: HumanBlock) -> None:
    """A worker process: apply ``(method, argument)`` requests to its block until the pipe closes."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle: it stops the workers
    while True:
        try:
            method, argument = connection.recv()
        except EOFError:
            return
        if method == "close":
            return
        try:
            if method == "block":
                result: Any = block
            else:
                result = getattr(block, method)(*argument)
            connection.send((True, result))
        except Exception as error:  # the parent re-raises it, with the worker's traceback as a note
            error.add_note(f"in the game-human worker:\n{traceback.format_exc()}")
            connection.send((False, error))


class GameHuman(BatchHuman):
    """``B`` game humans, one :class:`~experts.expert.GNEExpert` per sub-environment.

    Args:
        workers: Processes that solve the games, in ``[0, 256]``: the batch is split into that many contiguous
            blocks, each stepped by its own process while the others run; ``0`` solves in this process. With
            ``w`` free cores, ``w`` workers divide the step's solve time by about ``w``.
        **expert: Keyword arguments of every sub-environment's :class:`~experts.expert.GNEExpert` (e.g.
            ``obstacles="soft"``); ``players`` is ``"human"`` and ``config`` is the vector env's task. Unless
            given, ``obstacles`` is ``"hard"`` and ``deadline`` ``None``: the paper's game human
            (:meth:`~experts.expert.GNEExpert.paper`).
    """

    def __init__(self, workers: int = 0, **expert: Any) -> None:
        if "players" in expert or "config" in expert:
            raise ValueError("GameHuman sets players ('human') and config (the env's task) itself")
        if isinstance(workers, bool) or not isinstance(workers, int) or not 0 <= workers <= 256:
            raise ValueError(f"workers must be an integer in [0, 256], got {workers!r}")
        self.workers, self.expert_options = workers, expert
        self.blocks: list[HumanBlock] = []
        self._edges = np.zeros(1, dtype=int)
        self._pipes: list[Any] = []
        self._processes: list[Any] = []
        self._parallel = self._failed = False

    # ------------------------------------------------------------------------------------------ protocol
    def bind(self, num_envs: int, config: TaskConfig) -> None:
        """Build one expert per sub-environment (the games are built and compiled once per process, and shared)."""
        from experts.expert import GNEExpert

        super().bind(num_envs, config)
        if self._failed:
            self._failed = False
        else:
            self.close()
        options = {"obstacles": "hard", "deadline": None, **self.expert_options}
        experts = [GNEExpert("human", config=config, **options) for _ in range(num_envs)]
        self._split(experts, dict.fromkeys(COUNTS, 0))

    def set_workers(self, workers: int) -> None:
        """Solve with another number of worker processes from now on; the experts and their state are kept.

        The results do not depend on it: e.g. a resumed training run may use the cores its machine has.
        """
        if isinstance(workers, bool) or not isinstance(workers, int) or not 0 <= workers <= 256:
            raise ValueError(f"workers must be an integer in [0, 256], got {workers!r}")
        if self._failed:
            raise RuntimeError("the game human's workers failed, and their state with them: bind it again")
        blocks = self._gather()
        self.close()
        totals = {key: sum(block.totals[key] for block in blocks) for key in COUNTS}
        self.workers = workers
        self._split([expert for block in blocks for expert in block.experts], totals)

    def _split(self, experts: list[Any], totals: dict[str, int]) -> None:
        """Cut ``experts`` into one contiguous block per worker; one block, solved here, if there are none."""
        self._parallel = min(self.workers, len(experts)) > 0
        parts = min(self.workers, len(experts)) if self._parallel else 1
        self._edges = np.linspace(0, len(experts), parts + 1).round().astype(int)
        self.blocks = [HumanBlock(experts[a:b]) for a, b in self._slices()]
        self.blocks[0].totals = totals

    def reset_batch(self, mask: np.ndarray) -> None:
        """Forget the warm starts of the sub-environments that start an episode."""
        self._call("reset", [(mask[a:b],) for a, b in self._slices()])

    def act_batch(self, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Each sub-environment's game-human action (the game is deterministic: ``rng`` is not used)."""
        if len(obs) != self.num_envs:
            raise ValueError(f"obs must hold {self.num_envs} human observations (bind's num_envs), got {len(obs)}")
        return np.concatenate(self._call("act", [(obs[a:b],) for a, b in self._slices()]))

    def stats(self) -> dict[str, int]:
        """The :data:`COUNTS` summed over every expert and episode.

        They are the control steps, the solves, the solves that did not converge, the steps that replayed the
        previous plan and the steps without any plan.
        """
        totals = dict.fromkeys(COUNTS, 0)
        for part in self._call("stats", [() for _ in self._slices()]):
            for key in COUNTS:
                totals[key] += part[key]
        return totals

    @property
    def experts(self) -> list[Any]:
        """Every sub-environment's expert, in order (with workers: copies fetched from them, which they replace)."""
        return [expert for block in self._gather() for expert in block.experts]

    # ------------------------------------------------------------------------------------------ workers
    def _slices(self) -> list[tuple[int, int]]:
        return list(zip(self._edges[:-1].tolist(), self._edges[1:].tolist(), strict=True))

    def _call(self, method: str, arguments: list[tuple[Any, ...]]) -> list[Any]:
        """``method`` of every block with its arguments: in this process, or on every worker at once."""
        if self._failed:
            raise RuntimeError("the game human's workers failed, and their state with them: bind it again")
        if not self._parallel:
            return [getattr(block, method)(*args) for block, args in zip(self.blocks, arguments, strict=True)]
        self._start()
        try:
            for pipe, args in zip(self._pipes, arguments, strict=True):
                pipe.send((method, args))
            results = [pipe.recv() for pipe in self._pipes]  # every reply, so that none is left in a pipe
        except BaseException as error:  # a dead worker, or an interrupt between a request and its reply
            codes = [process.exitcode for process in self._processes]
            self._stop()
            if isinstance(error, EOFError | OSError):
                raise RuntimeError(f"a game-human worker stopped (exit codes {codes}): {error!r}") from error
            raise
        for ok, value in results:
            if not ok:
                raise value
        return [value for _, value in results]

    def _stop(self) -> None:
        """End every worker at once, without its state (after a failure: the blocks here are stale)."""
        for pipe, process in zip(self._pipes, self._processes, strict=True):
            pipe.close()
            process.terminate()
            process.join(timeout=5)
        self._pipes, self._processes = [], []
        self._failed = True  # the blocks here are stale: every call fails until bind

    def _start(self) -> None:
        """Start the workers on the current blocks (lazily: a bound or unpickled human owns its experts)."""
        if self._processes:
            return
        context = multiprocessing.get_context("spawn")  # no fork of a parent that holds torch's threads
        for block in self.blocks:
            parent, child = context.Pipe()
            process = context.Process(target=_serve, args=(child, block), daemon=True)
            process.start()
            child.close()
            self._pipes.append(parent)
            self._processes.append(process)

    def _gather(self) -> list[HumanBlock]:
        """The current blocks, from the workers if they run (their experts hold the warm starts)."""
        if self._processes:
            self.blocks = self._call("block", [() for _ in self._slices()])
        return self.blocks

    def close(self) -> None:
        """Stop the workers (the blocks they held are fetched first, so the human stays usable)."""
        if not self._processes:
            return
        try:
            self._gather()
        finally:
            for pipe, process in zip(self._pipes, self._processes, strict=True):
                with contextlib.suppress(OSError):  # already gone
                    pipe.send(("close", ()))
                process.join(timeout=10)
                if process.is_alive():
                    process.terminate()
                    process.join(timeout=5)
                pipe.close()
            self._pipes, self._processes = [], []

    def __getstate__(self) -> dict[str, Any]:
        """The options and the blocks' experts (from the workers), without the processes."""
        blocks = self._gather()
        state = dict(self.__dict__)
        state.update(blocks=blocks, _pipes=[], _processes=[])
        return state

    def __del__(self) -> None:
        try:
            for pipe in self._pipes:
                pipe.close()  # a worker sees EOF and exits
        except Exception:  # at interpreter shutdown: the daemons end with it
            pass
