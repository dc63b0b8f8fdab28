"""Vectorised envs for training: several envs per worker process, or per thread.

SB3's :class:`~stable_baselines3.common.vec_env.SubprocVecEnv` runs one env per process,
so on a machine with few cores the policy sees a batch of only a few observations per step.
Its forward pass over the paper's network costs about as much for 2 observations as for 16
(it reads the same weights), and the per-step bookkeeping in the learner (normaliser,
rollout buffer, distributions) is paid per batch too. :class:`WorkerPoolVecEnv` spreads
``n_envs`` envs over ``n_workers`` processes; each worker steps its share with SB3's own
:class:`~stable_baselines3.common.vec_env.DummyVecEnv` (auto-reset, ``terminal_observation``
and ``TimeLimit.truncated`` as usual), so the vectorised semantics are SB3's. With
``inline=True`` the learner's own process steps the last share while the workers step
theirs, so its core works instead of waiting on the pipes. :class:`ThreadedVecEnv` steps
the same envs on threads of the learner's process instead (MuJoCo's step releases the GIL):
no pipes, no pickling, no processes to wake.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any, cast

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv
from stable_baselines3.common.vec_env.base_vec_env import (
    CloudpickleWrapper,
    VecEnvIndices,
    VecEnvObs,
    VecEnvStepReturn,
)


class WorkerError(RuntimeError):
    """An env raised inside a worker process; the message carries its traceback."""


def _handlers(envs: DummyVecEnv) -> dict[str, Callable[[Any], Any]]:
    """What a worker does for each request, on its share of the envs."""
    return {
        "step": lambda actions: (*envs.step(actions), list(envs.reset_infos)),
        "reset": lambda seeds_options: _reset(envs, *seeds_options),
        "spaces": lambda _: (envs.observation_space, envs.action_space),
        "get_attr": lambda args: envs.get_attr(*args),
        "has_attr": lambda name: envs.has_attr(name),
        "set_attr": lambda args: envs.set_attr(*args),
        "env_method": lambda args: envs.env_method(args[0], *args[1], indices=args[3], **args[2]),
        "is_wrapped": lambda args: envs.env_is_wrapped(*args),
        "render": lambda _: envs.get_images(),
    }


def _worker(
    remote: Any, parent_remote: Any, env_fns: CloudpickleWrapper, spin: float = 0.0
) -> None:
    parent_remote.close()
    try:
        envs = DummyVecEnv(env_fns.var)
    except Exception:  # a bad option or object: the main process raises it at its first request
        remote.send(("error", traceback.format_exc()))
        remote.close()
        return
    handlers = _handlers(envs)
    while True:
        try:
            _spin_until_readable(remote, spin)
            command, data = remote.recv()
        except (EOFError, KeyboardInterrupt):
            break
        if command == "close":
            envs.close()
            remote.close()
            break
        try:
            remote.send(("ok", handlers[command](data)))
        except Exception:  # sent to the main process, which raises it there
            remote.send(("error", traceback.format_exc()))


SPIN_SECONDS = 0.005
"""How long a waiting end of a pipe polls before it blocks, with an inline share (one
process per core) and while the machine has a core to spare: a virtual CPU that blocks may
be descheduled by its host, and waking it can cost about as much as the step it waited for.
On a machine already running more than a process per core, polling would only take time
from the others, so the wait blocks at once."""

_load = {"checked": -1.0, "spare_core": True}


def _spare_core() -> bool:
    """Whether the 1-minute load average (this run's own processes included) leaves room
    for a poll: below the core count plus one (checked once a second)."""
    now = time.monotonic()
    if now - _load["checked"] > 1.0:
        _load["checked"] = now
        _load["spare_core"] = os.getloadavg()[0] < (os.cpu_count() or 1) + 1
    return bool(_load["spare_core"])


def _spin_until_readable(remote: Any, seconds: float) -> None:
    """Poll ``remote`` for up to ``seconds`` while a core is spare (then the caller's read
    blocks as usual)."""
    if seconds <= 0 or not _spare_core():
        return
    deadline = time.perf_counter() + seconds
    while not remote.poll() and time.perf_counter() < deadline:
        pass


class _InlineWorker:
    """A worker's share stepped in the learner's own process, behind the pipe interface:
    ``send`` does the request at once, ``recv`` returns its answer."""

    def __init__(self, env_fns: Sequence[Callable[[], gym.Env]]) -> None:
        self.envs: DummyVecEnv | None = None
        self._answer: tuple[str, Any] = ("ok", None)
        try:
            self.envs = DummyVecEnv(list(env_fns))
        except Exception:
            self._error = traceback.format_exc()
        else:
            self._handlers = _handlers(self.envs)

    def send(self, request: tuple[str, Any]) -> None:
        command, data = request
        if self.envs is None:
            self._answer = ("error", self._error)
        elif command == "close":
            self.envs.close()
        else:
            try:
                self._answer = ("ok", self._handlers[command](data))
            except Exception:  # raised as the workers' errors are, by _receive_all
                self._answer = ("error", traceback.format_exc())

    def recv(self) -> tuple[str, Any]:
        return self._answer

    def close(self) -> None:
        pass


def _reset(envs: DummyVecEnv, first_seed: int | None, options: list[dict]) -> tuple:
    if first_seed is not None:  # VecEnv.seed gave the envs consecutive seeds
        envs.seed(first_seed)
    envs.set_options(options)
    return envs.reset(), envs.reset_infos


def _shares(n_envs: int, n_workers: int, last: int | None = None) -> list[range]:
    """Contiguous shares of ``n_envs`` envs, as even as possible, or with ``last`` envs in
    the last share and the rest spread evenly over the others."""
    if last is None or n_workers == 1:
        bounds = [worker * n_envs // n_workers for worker in range(n_workers + 1)]
    else:
        rest, others = n_envs - last, n_workers - 1
        bounds = [worker * rest // others for worker in range(others + 1)] + [n_envs]
    return [range(bounds[w], bounds[w + 1]) for w in range(n_workers)]


class WorkerPoolVecEnv(VecEnv):
    """``len(env_fns)`` envs in ``n_workers`` subprocesses, in contiguous shares as even as
    possible (5 envs over 2 workers: envs 0-1 and 2-4).

    Args:
        env_fns: constructors of the envs (picklable with cloudpickle).
        n_workers: workers, between 1 and ``len(env_fns)``.
        start_method: multiprocessing start method (default: forkserver where available,
            as for SB3's SubprocVecEnv).
        inline: the last share is stepped by the learner's own process, while the worker
            processes step theirs (``n_workers - 1`` processes): the learner's core works
            instead of waiting, and that share needs no pipe.
        inline_envs: with ``inline``, how many envs that last share holds (None: an even
            share); the learner also runs the policy, so a smaller share balances the load.
    """

    def __init__(
        self,
        env_fns: Sequence[Callable[[], gym.Env]],
        n_workers: int,
        start_method: str | None = None,
        inline: bool = False,
        inline_envs: int | None = None,
    ) -> None:
        n_envs = len(env_fns)
        if not 1 <= n_workers <= n_envs:
            raise ValueError(f"n_workers must be between 1 and n_envs={n_envs}, got {n_workers}")
        if inline_envs is not None and not (inline and 1 <= inline_envs <= n_envs - n_workers + 1):
            raise ValueError(
                f"inline_envs needs inline=True and must leave each of the {n_workers - 1} "
                f"worker processes an env: between 1 and {n_envs - n_workers + 1}, "
                f"got {inline_envs}"
            )
        if start_method is None:
            forkserver = "forkserver" in mp.get_all_start_methods()
            start_method = "forkserver" if forkserver else "spawn"
        context = mp.get_context(start_method)
        self._shares = _shares(n_envs, n_workers, inline_envs)
        self.remotes: list[Any] = []
        self.processes: list[Any] = []
        self._spin = SPIN_SECONDS if inline else 0.0
        for share in self._shares[:-1] if inline else self._shares:
            remote, work_remote = context.Pipe()
            fns = CloudpickleWrapper([env_fns[i] for i in share])
            # typeshed's BaseContext (what get_context(str) returns) lacks Process; every
            # concrete context has it.
            process = context.Process(  # type: ignore[attr-defined]
                target=_worker, args=(work_remote, remote, fns, self._spin), daemon=True
            )
            process.start()
            work_remote.close()
            self.remotes.append(remote)
            self.processes.append(process)
        if inline:  # last, so that step_async sends to every process before stepping it
            self.remotes.append(_InlineWorker([env_fns[i] for i in self._shares[-1]]))
        self.waiting, self.closed = False, False
        for remote in self.remotes:  # every worker answers, so one that failed to build its
            remote.send(("spaces", None))  # envs is reported here
        try:
            observation_space, action_space = self._receive_all(self.remotes)[0]
        except (WorkerError, EOFError, OSError):
            for process in self.processes:
                process.terminate()
                process.join()
            raise
        super().__init__(n_envs, observation_space, action_space)

    # ------------------------------------------------------------------ stepping
    def step_async(self, actions: np.ndarray) -> None:
        for remote, share in zip(self.remotes, self._shares, strict=True):
            remote.send(("step", actions[share.start : share.stop]))
        self.waiting = True

    def step_wait(self) -> VecEnvStepReturn:
        try:
            results = self._receive_all(self.remotes)
        finally:
            self.waiting = False
        obs, rewards, dones, infos, reset_infos = zip(*results, strict=True)
        self.reset_infos = [info for share in reset_infos for info in share]
        return (
            _concatenate(obs),
            np.concatenate(rewards),
            np.concatenate(dones),
            [info for share in infos for info in share],
        )

    def reset(self) -> VecEnvObs:
        for remote, share in zip(self.remotes, self._shares, strict=True):
            options = [self._options[i] for i in share]
            remote.send(("reset", (self._seeds[share.start], options)))
        results = self._receive_all(self.remotes)
        obs, reset_infos = zip(*results, strict=True)
        self.reset_infos = [info for share in reset_infos for info in share]
        self._reset_seeds()
        self._reset_options()
        return _concatenate(obs)

    def close(self) -> None:
        if self.closed:
            return
        if self.waiting:
            for remote in self.remotes:
                remote.recv()
        for remote in self.remotes:
            remote.send(("close", None))
        for process in self.processes:
            process.join()
        for remote in self.remotes:
            remote.close()
        self.closed = True

    # ------------------------------------------------------------- env access
    def get_images(self) -> Sequence[np.ndarray | None]:
        for remote in self.remotes:
            remote.send(("render", None))
        return [image for share in self._receive_all(self.remotes) for image in share]

    def has_attr(self, attr_name: str) -> bool:
        self.remotes[0].send(("has_attr", attr_name))
        return bool(self._receive(self.remotes[0]))

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return self._gather("get_attr", lambda local: (attr_name, local), indices)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._gather("set_attr", lambda local: (attr_name, value, local), indices)

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        return self._gather(
            "env_method", lambda local: (method_name, method_args, method_kwargs, local), indices
        )

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        return self._gather("is_wrapped", lambda local: (wrapper_class, local), indices)

    # ---------------------------------------------------------------- helpers
    def _gather(
        self, command: str, payload: Callable[[Any], Any], indices: VecEnvIndices = None
    ) -> list[Any]:
        """Send ``command`` to the workers holding ``indices``; their answers, in env order."""
        wanted = set(self._get_indices(indices))
        asked = []
        for remote, share in zip(self.remotes, self._shares, strict=True):
            local = [i - share.start for i in share if i in wanted]
            if local:
                remote.send((command, payload(local)))
                asked.append(remote)
        return [answer for share in self._receive_all(asked) for answer in share or []]

    def _receive(self, remote: Any) -> Any:
        return self._receive_all([remote])[0]

    def _receive_all(self, remotes: Sequence[Any]) -> list[Any]:
        """Every worker's answer (all are read, so none is left in a pipe), or the error."""
        for remote in remotes:
            if not isinstance(remote, _InlineWorker):
                _spin_until_readable(remote, self._spin)
        answers = [remote.recv() for remote in remotes]
        for status, value in answers:
            if status == "error":
                raise WorkerError(f"an env failed in a worker process:\n{value}")
        return [value for _, value in answers]


def _concatenate(parts: Sequence[VecEnvObs]) -> VecEnvObs:
    """Stack the workers' batched observations along the env axis."""
    if isinstance(parts[0], dict):
        dicts = cast(Sequence[dict[str, np.ndarray]], parts)
        return {key: np.concatenate([part[key] for part in dicts]) for key in dicts[0]}
    return np.concatenate(cast(Sequence[np.ndarray], parts))


class ThreadedVecEnv(DummyVecEnv):
    """SB3's :class:`~stable_baselines3.common.vec_env.DummyVecEnv` with each step's envs
    stepped on ``n_threads`` threads of the learner's own process, in contiguous shares.

    ``mujoco.mj_step`` releases the GIL, so the physics of the shares runs in parallel while
    the Python around it takes turns; there are no worker processes, pipes or pickled
    observations. Each env is stepped, reset and stored exactly as ``DummyVecEnv`` does
    (auto-reset, ``terminal_observation``, ``TimeLimit.truncated``), so the results are those
    of ``DummyVecEnv`` and :class:`WorkerPoolVecEnv` for the same seeds. Envs that render
    (an OpenGL context is bound to the thread that made it) belong in processes instead.
    """

    def __init__(self, env_fns: Sequence[Callable[[], gym.Env]], n_threads: int) -> None:
        if not 1 <= n_threads <= len(env_fns):
            raise ValueError(
                f"n_threads must be between 1 and n_envs={len(env_fns)}, got {n_threads}"
            )
        super().__init__(list(env_fns))
        self._shares = _shares(self.num_envs, n_threads)
        self._pool = ThreadPoolExecutor(n_threads, thread_name_prefix="graff-env")

    def step_wait(self) -> VecEnvStepReturn:
        for future in [self._pool.submit(self._step_share, share) for share in self._shares]:
            future.result()  # raises an env's exception here, in the learner's thread
        return (
            self._obs_from_buf(),
            np.copy(self.buf_rews),
            np.copy(self.buf_dones),
            list(self.buf_infos),  # each step's info is a new dict: no deep copy needed
        )

    def _step_share(self, share: range) -> None:
        """DummyVecEnv.step_wait's loop body, for the envs of one share."""
        for index in share:
            env = self.envs[index]
            obs, reward, terminated, truncated, info = env.step(self.actions[index])
            self.buf_rews[index] = float(reward)
            self.buf_dones[index] = terminated or truncated
            info["TimeLimit.truncated"] = truncated and not terminated
            self.buf_infos[index] = info
            if self.buf_dones[index]:
                info["terminal_observation"] = obs
                obs, self.reset_infos[index] = env.reset()
            self._save_obs(index, obs)

    def close(self) -> None:
        self._pool.shutdown(wait=True)
        super().close()
