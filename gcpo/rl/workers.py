"""Training envs stepped in worker processes, several envs per worker, with the same results as
stepping them all in this process.

SB3's ``SubprocVecEnv`` keeps one env per process and pays a pipe round trip per env and step.
:class:`WorkerVecEnv` splits the ``n_envs`` envs into ``n_workers`` blocks of consecutive envs:
this process steps the first block itself while ``n_workers - 1`` worker processes step the
others, each answering once per step. One training thus fills ``n_workers`` cores during its
rollouts; the learner stays in this process: the policy forward on one core, the PPO update on
``n_workers`` torch threads while the workers wait (``KLRegularizedPPO.update_threads``, set by
:func:`gcpo.pipeline.models.build_kl_ppo`). The curriculum's evaluation rounds are flown by all
of the processes, a consecutive part of the goals each (:meth:`WorkerVecEnv.evaluate_goals`).

Why the results are the same as :class:`gcpo.rl.policies.InfoCopyDummyVecEnv`'s, bit for bit,
for any number of workers:

- env ``i`` is built, seeded (``seed + i`` at its first reset) and stepped exactly as in the
  in-process vec env; an env's trajectory depends only on its own actions, seed and goals;
- the actions of all envs still come from one forward pass over the whole batch, here;
- goal sources stay in this process. A curriculum's :class:`~gcpo.rl.curriculum_callback.GoalQueue`
  is shared by all envs and deals goals in the order the envs ask for them: the in-process vec
  env steps env 0, 1, ... and resets each finished one at once, so the queue deals the finished
  envs' goals in env order within a step. Here a worker does not reset an env that has a goal
  source; this process draws the goals of the finished envs in env order and sends them back as
  ``reset(options={"goal": g})``, which the env treats exactly like a goal from its own source.
  A source is therefore called here with ``rng=None`` (the env's generator lives in the worker);
  a source that returns None still gives a uniform goal from the env's own generator.

The infos, rewards, dones, terminal observations and ``reset_infos`` are those of the
in-process vec env. Workers start with ``spawn`` (never ``fork``: the parent holds torch's
threads) and stop when the vec env is closed or garbage-collected.
"""

from __future__ import annotations

import io
import multiprocessing as mp
import time
from multiprocessing.connection import Connection
from typing import Any, Callable, Iterable, Mapping, Sequence

import numpy as np
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn

GoalSource = Callable[[Any], "np.ndarray | None"]


def blocks(n_envs: int, n_workers: int) -> list[list[int]]:
    """The env indices of each worker: ``n_workers`` consecutive blocks, sizes differing by 1 at most."""
    if n_workers < 1 or n_envs < 1:
        raise ValueError(f"need n_envs >= 1 and n_workers >= 1, got {n_envs} and {n_workers}")
    n = min(n_workers, n_envs)
    return [list(map(int, b)) for b in np.array_split(np.arange(n_envs), n)]


# ---------------------------------------------------------------------------- a block of envs
class _Block:
    """The envs of one block and the commands they answer (in a worker process, or here)."""

    def __init__(self, env_kwargs: Mapping[str, Any], n: int) -> None:
        from gcpo.rl.policies import _training_env

        self.envs = [_training_env(dict(env_kwargs)) for _ in range(n)]
        self.held = [False] * n  # an env whose next goal comes from the parent: not reset here when done
        self._evaluator: tuple[Any, Any] | None = None  # (its kwargs, a GoalEvaluator): see _evaluate
        self._actor: dict[str, Any] | None = None  # the rollout policy the parent sent: see set_policy

    def spaces(self) -> tuple:
        return self.envs[0].observation_space, self.envs[0].action_space

    def handle(self, cmd: str, arg: Any) -> Any:
        envs = self.envs
        if cmd == "step":
            return _step(envs, self.held, arg)
        if cmd == "reset":  # arg: [(local index, seed, options)]
            return [envs[k].reset(seed=seed, **({"options": options} if options else {})) for k, seed, options in arg]
        if cmd == "hold":
            self.held = list(arg)
            return None
        if cmd == "get_attr":
            name, idx = arg
            return [getattr(envs[k], name) for k in idx]
        if cmd == "set_attr":
            name, value, idx = arg
            for k in idx:
                setattr(envs[k], name, value)
            return None
        if cmd == "env_method":
            name, args, kwargs, idx = arg
            return [getattr(envs[k], name)(*args, **kwargs) for k in idx]
        if cmd == "evaluate":  # arg: (policy or torch.save bytes of it, goals, env kwargs, n envs)
            return self._evaluate(*arg)
        if cmd == "policy":  # arg: (policy_bytes(...) of the rollout policy, this block's gSDE noise)
            return self.set_policy(*arg)
        if cmd == "is_wrapped":
            from stable_baselines3.common import env_util

            cls, idx = arg
            return [env_util.is_wrapped(envs[k], cls) for k in idx]
        raise ValueError(f"unknown command {cmd!r}")

    def _evaluate(self, policy: Any, goals: np.ndarray, env_kwargs: Mapping[str, Any], n_envs: int) -> Any:
        """Fly ``goals`` deterministically with ``policy`` (sent as bytes to a worker) on this
        block's evaluation envs (built at the first call, rebuilt if the kwargs change)."""
        from gcpo.rl.evaluation import GoalEvaluator  # (a worker imports it at its first evaluation)

        if isinstance(policy, bytes):
            policy = _policy_from_bytes(policy)[0]
        key = (repr(sorted(dict(env_kwargs).items())), int(n_envs))
        if self._evaluator is None or self._evaluator[0] != key:
            self._evaluator = (key, GoalEvaluator(env_kwargs=env_kwargs, n_envs=int(n_envs)))
        return self._evaluator[1].evaluate(policy, goals, deterministic=True)

    def set_policy(self, payload: bytes, noise: tuple) -> None:
        """Keep the rollout policy of :class:`BlockForward` (its weights and action bounds in
        ``payload``, shared by the workers; ``noise``: gSDE's exploration matrix and this block's
        rows of the per-env matrices); built once, its weights loaded at every call."""
        import torch as th

        from gcpo.rl.policies import rollout_forward

        saved = th.load(io.BytesIO(payload), weights_only=False)
        if self._actor is None or self._actor["key"] != saved["key"]:
            policy = _policy_from_bytes(payload, saved)[0]
            fast = rollout_forward(policy)
            if fast is None:
                raise ValueError(f"{type(policy).__name__} has no exact rollout forward (gcpo.rl.policies.rollout_forward)")
            self._actor = {"key": saved["key"], "policy": policy, "forward": fast}
        else:
            self._actor["policy"].load_state_dict(saved["state_dict"], strict=True)
        dist = self._actor["policy"].action_dist
        dist.exploration_mat, dist.exploration_matrices = noise
        self._actor["bounds"] = saved["bounds"]

    def act(self, obs: np.ndarray) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
        """The rollout policy's actions, values and log-probabilities at this block's ``obs`` (as
        ``policy.forward``), and the actions clipped to the action bounds (as SB3's
        ``collect_rollouts`` clips them before stepping)."""
        import torch as th

        if self._actor is None:
            raise RuntimeError("act before the rollout policy was sent")
        n = len(obs)
        with th.no_grad():
            actions, values, log_probs = self._actor["forward"](_pad_rows(th.as_tensor(obs)))
        actions_np, values, log_probs = actions[:n].numpy(), values[:n], log_probs[:n]
        low, high = self._actor["bounds"]
        return (actions_np, values.numpy(), log_probs.numpy()), np.clip(actions_np, low, high)

    def close(self) -> None:
        for env in self.envs:
            env.close()
        if self._evaluator is not None:
            for env in self._evaluator[1].envs:
                env.close()


def _worker(conn: Connection, env_kwargs: dict[str, Any], n: int) -> None:
    """A worker process's loop: build its block of ``n`` envs, answer one command at a time until ``close``."""
    block = None
    try:
        import torch as th

        th.set_num_threads(1)  # its evaluations' policy forward (the training process's own count: 1)
        block = _Block(env_kwargs, n)
        _warm_up_torch()
        conn.send(("ok", block.spaces()))
        while True:
            _await(conn)
            cmd, arg = conn.recv()
            if cmd == "close":
                break
            if cmd == "act":  # one answer: the forward's and the step's with its clipped actions
                result, clipped = block.act(arg)
                conn.send(("ok", (result, block.handle("step", clipped))))
                continue
            conn.send(("ok", block.handle(cmd, arg)))
    except (EOFError, KeyboardInterrupt):
        pass
    except BaseException as e:  # the parent raises it
        try:
            conn.send(("error", f"{type(e).__name__}: {e}"))
        except (BrokenPipeError, OSError):
            pass
    finally:
        if block is not None:
            block.close()
        conn.close()


def _warm_up_torch() -> None:
    """Run the ops of a policy's forward pass once on small tensors and build an optimizer, so
    that a worker's first evaluation or rollout forward does not pay for torch's lazy start-up
    (its BLAS, its kernels' first calls, the imports of the first optimizer: ~2 s here) inside a
    training's steps, but during the worker's own start-up."""
    import torch as th
    from torch.nn import functional as F

    with th.no_grad():
        x = th.ones(4, 8)
        h = th.tanh(F.linear(x, th.ones(8, 8), th.zeros(8)))
        th.bmm(h.unsqueeze(1), th.ones(4, 8, 2)).squeeze(1).exp().sqrt().sum(dim=1)
        th.mm(h**2, th.ones(8, 2))
    th.optim.Adam([th.zeros(1, requires_grad=True)])  # a policy builds one: the first pulls in torch's compiler stack


SPIN_S = 0.002
"""how long a wait for the other side of a pipe polls before it blocks: the commands of a rollout
come every millisecond or so, and a process that blocks between them is put to sleep and woken
again at every step (on a virtual machine an idle vCPU halts: a wake-up costs tens of
microseconds and the woken one starts cold); a longer pause (a PPO update) blocks"""


def _await(conn: Any, spin_s: float = SPIN_S) -> None:
    """Return once ``conn`` has something to read: poll for ``spin_s``, then block."""
    if conn.poll(0):
        return
    deadline = time.perf_counter() + spin_s
    while time.perf_counter() < deadline:
        if conn.poll(0):
            return
    conn.poll(None)


class _LocalConn:
    """The first block, stepped in this process behind the same send/recv as a worker's pipe: a
    command is run when its answer is read, so the workers step their blocks meanwhile."""

    def __init__(self, env_kwargs: Mapping[str, Any], n: int) -> None:
        self.block = _Block(env_kwargs, n)
        self._pending: list[tuple[str, Any]] = [("spaces", None)]

    def send(self, msg: tuple[str, Any]) -> None:
        if msg[0] == "close":
            self.block.close()
        else:
            self._pending.append(msg)

    def recv(self) -> tuple[str, Any]:
        cmd, arg = self._pending.pop(0)
        return "ok", (self.block.spaces() if cmd == "spaces" else self.block.handle(cmd, arg))

    def close(self) -> None:
        pass


def _step(envs: list, held: list[bool], actions: np.ndarray) -> tuple:
    """Step every env of a block as ``InfoCopyDummyVecEnv.step_wait`` does; an env that ends and
    is ``held`` is left unreset (``pending``) for the parent to reset with its next goal."""
    n = len(envs)
    obs = np.empty((n,) + envs[0].observation_space.shape, dtype=envs[0].observation_space.dtype)
    rews = np.zeros(n, dtype=np.float32)
    dones = np.zeros(n, dtype=bool)
    infos: list[dict] = []
    resets: dict[int, dict] = {}
    pending: list[int] = []
    for k, env in enumerate(envs):
        o, rews[k], terminated, truncated, info = env.step(actions[k])
        dones[k] = terminated or truncated
        info["TimeLimit.truncated"] = truncated and not terminated
        if dones[k]:
            info["terminal_observation"] = o
            if held[k]:
                pending.append(k)
            else:
                o, resets[k] = env.reset()
        obs[k] = o
        infos.append(info)
    return obs, rews, dones, infos, resets, pending


def _no_schedule(_: float) -> float:
    """The learning-rate schedule of a policy rebuilt in a worker (never trained there)."""
    return 0.0


def policy_bytes(policy: Any, **extra: Any) -> bytes:
    """``policy`` as SB3's ``policy.save`` writes it (its class, constructor kwargs and weights,
    with :func:`_no_schedule` for its learning-rate schedule: no bound method of it), plus
    ``extra``, as ``torch.save`` bytes for a worker."""
    import torch as th

    data = dict(policy._get_constructor_parameters(), lr_schedule=_no_schedule)
    buf = io.BytesIO()
    th.save({"cls": type(policy), "data": data, "state_dict": policy.state_dict(), **extra}, buf)
    return buf.getvalue()


PAD_ROWS = 4
"""a block's forward pass runs on its rows padded with zero rows to a multiple of this: MKL's
matrix products (AVX2 path) compute rows in groups of 4, and a pass over a multiple of 4 rows
gives the rows of a 16-row pass bit for bit, one over 1, 2, 3, 5 or 6 rows does not, here
(:class:`BlockForward` checks it at run time all the same; a batch of envs that is not a
multiple of 4 fails that check)"""


def _pad_rows(x: Any) -> Any:
    """``x`` with zero rows appended up to a multiple of :data:`PAD_ROWS` rows."""
    import torch as th

    extra = -len(x) % PAD_ROWS
    return x if extra == 0 else th.cat([x, x.new_zeros((extra, *x.shape[1:]))])


def _policy_from_bytes(payload: bytes, saved: Any = None) -> tuple[Any, dict[str, Any]]:
    """The policy :func:`policy_bytes` wrote (strict ``load_state_dict``), and the saved dict."""
    import torch as th

    if saved is None:
        saved = th.load(io.BytesIO(payload), weights_only=False)
    policy = saved["cls"](**saved["data"])
    policy.load_state_dict(saved["state_dict"], strict=True)
    return policy, saved


# ---------------------------------------------------------------------------- the vec env
class WorkerVecEnv(VecEnv):
    """``n_envs`` training envs (``Monitor(PolicyObservation(make_goal_env(env_kwargs)))``,
    as :func:`gcpo.rl.policies.make_vec_env` builds them) stepped by ``n_workers`` processes, this
    one included (:func:`blocks` gives each its envs).

    A drop-in for the in-process vec env with the same results (module doc); goal sources are
    installed with :meth:`set_goal_sources` (:func:`gcpo.rl.policies.set_goal_sources` does it).
    """

    def __init__(self, env_kwargs: Mapping[str, Any], n_envs: int, n_workers: int, *, start_method: str = "spawn"):
        self.blocks = blocks(int(n_envs), int(n_workers))
        self._where = [(w, k) for w, b in enumerate(self.blocks) for k in range(len(b))]
        ctx = mp.get_context(start_method)
        self._conns: list[Any] = []
        self._procs: list[Any] = [None]  # the first block is stepped here
        self.closed = False
        for b in self.blocks[1:]:
            parent, child = ctx.Pipe()
            p = ctx.Process(target=_worker, args=(child, dict(env_kwargs), len(b)), daemon=True)
            p.start()
            child.close()
            self._conns.append(parent)
            self._procs.append(p)
        self._conns.insert(0, _LocalConn(env_kwargs, len(self.blocks[0])))
        spaces = [self._answer(w) for w in range(len(self._conns))][0]
        self._sources: list[GoalSource | None] = [None] * int(n_envs)
        self._armed = [False] * len(self._conns)  # a worker that steps the actions of its own forward pass (act)
        self._fill: Sequence[Any] = ()  # the forward's tensors its answers fill in (act_async)
        super().__init__(int(n_envs), *spaces)

    @property
    def n_workers(self) -> int:
        return len(self._conns)

    # ------------------------------------------------------------------ plumbing
    def _answer(self, w: int) -> Any:
        try:
            if w:
                _await(self._conns[w])
            status, value = self._conns[w].recv()
        except EOFError:
            raise RuntimeError(f"env worker {w} (pid {self._procs[w].pid}) died") from None
        if status != "ok":
            raise RuntimeError(f"env worker {w}: {value}")
        return value

    def _send(self, w: int, cmd: str, arg: Any) -> None:
        try:
            self._conns[w].send((cmd, arg))
        except (BrokenPipeError, OSError):
            raise RuntimeError(f"env worker {w} (pid {self._procs[w].pid}) died") from None

    def _call(self, cmd: str, per_worker: Sequence[Any]) -> list[Any]:
        """Send ``(cmd, arg)`` to each worker with an arg that is not None; the answers, in worker order."""
        sent = [w for w, a in enumerate(per_worker) if a is not None]
        for w in sent:
            self._send(w, cmd, per_worker[w])
        return [self._answer(w) if w in sent else None for w in range(self.n_workers)]

    def _split(self, indices: VecEnvIndices) -> list[list[int] | None]:
        """The local indices of each worker's envs among ``indices`` (None: none of them)."""
        per: list[list[int]] = [[] for _ in range(self.n_workers)]
        for i in self._get_indices(indices):
            w, k = self._where[i]
            per[w].append(k)
        return [p or None for p in per]

    def _gather(self, indices: VecEnvIndices, answers: list[Any]) -> list[Any]:
        pos = [0] * self.n_workers
        out = []
        for i in self._get_indices(indices):
            w, _ = self._where[i]
            out.append(answers[w][pos[w]])
            pos[w] += 1
        return out

    # ------------------------------------------------------------------ goal sources
    def set_goal_sources(self, sources: Sequence[GoalSource | None]) -> None:
        """One goal source (or None: uniform goals) per env, called here at each of its resets."""
        if len(sources) != self.num_envs:
            raise ValueError(f"got {len(sources)} goal sources for {self.num_envs} envs")
        self._sources = list(sources)
        held = [s is not None for s in self._sources]
        self._call("hold", [[held[i] for i in b] for b in self.blocks])

    def _options_with_goal(self, i: int, options: dict[str, Any] | None) -> dict[str, Any] | None:
        source = self._sources[i]
        if source is None or (options and "goal" in options):
            return options or None
        return dict(options or {}, goal=source(None))

    # ------------------------------------------------------------------ evaluations
    def evaluate_goals(self, policy: Any, goals: np.ndarray, *, env_kwargs: Mapping[str, Any], n_envs: int) -> Any:
        """:meth:`gcpo.rl.evaluation.GoalEvaluator.evaluate` of ``policy`` (deterministic) on
        ``goals``, the goals split into consecutive parts flown side by side by this process and
        the workers, each on ``n_envs`` evaluation envs of ``env_kwargs``. The same
        :class:`~gcpo.rl.evaluation.EvalResult`, bit for bit, as one evaluator flying them all: a
        goal's episode depends on its goal and the policy only, and the evaluator's forward
        passes are in blocks of a fixed size (tested)."""
        from gcpo.rl.evaluation import concat_results

        goals = np.asarray(goals, dtype=np.float64).reshape(-1, 3)
        parts = np.array_split(goals, min(self.n_workers, max(1, len(goals))))
        sent = policy_bytes(policy)
        args: list[Any] = [(policy if w == 0 else sent, part, dict(env_kwargs), int(n_envs))
                           for w, part in enumerate(parts)]  # fmt: skip
        args += [None] * (self.n_workers - len(args))
        return concat_results([a for a in self._call("evaluate", args) if a is not None])

    # ------------------------------------------------------------------ rollout forward in the workers
    def rollout_forward(self, policy: Any, fast: Callable[..., Any]) -> Callable[..., Any]:
        """A ``policy.forward`` for one of SB3's ``collect_rollouts`` on this vec env: each worker
        runs the forward pass of its own block of envs and steps them at once
        (:class:`BlockForward`), where that gives the bytes of ``fast`` (the whole batch at once,
        :func:`gcpo.rl.policies.rollout_forward`); ``fast`` itself otherwise."""
        from stable_baselines3.common.distributions import StateDependentNoiseDistribution

        if self.n_workers < 2 or type(policy.action_dist) is not StateDependentNoiseDistribution:
            return fast  # diagonal noise draws its random numbers at every step: here, in env order
        return BlockForward(self, policy, fast)

    def set_rollout_policy(self, payload: bytes, noises: Sequence[tuple]) -> None:
        """Send each worker (from the second block on) the rollout policy's ``payload`` and its
        block's gSDE noise (:meth:`_Block.set_policy`)."""
        self._call("policy", [None, *((payload, noise) for noise in noises)])

    def act_async(self, obs: Sequence[np.ndarray], out: Sequence[Any]) -> None:
        """Ask each worker (from the second block on) for the forward pass at ``obs[w]``, its
        block's observations; it steps its envs with those actions clipped as SB3 clips them, and
        answers both at once. :meth:`step_wait` writes each worker's actions, values and
        log-probabilities into its rows of the ``out`` arrays (``(actions, values, log_probs)`` of
        the whole batch: numpy views of the forward's tensors) before it returns, and the next
        :meth:`step_async` leaves those workers' rows of its actions alone (they stand for these)."""
        for w in range(1, self.n_workers):
            self._send(w, "act", obs[w])
            self._armed[w] = True
        self._fill = out

    # ------------------------------------------------------------------ VecEnv
    def reset(self) -> VecEnvObs:
        per: list[list] = [[] for _ in range(self.n_workers)]
        for i in range(self.num_envs):  # goals drawn in env order, as the in-process vec env does
            w, k = self._where[i]
            per[w].append((k, self._seeds[i], self._options_with_goal(i, self._options[i])))
        answers = self._call("reset", per)
        obs = []
        for i, (o, info) in enumerate(self._gather(None, answers)):
            self.reset_infos[i] = info
            obs.append(o)
        self._reset_seeds()
        self._reset_options()
        return np.stack(obs)

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions)
        for w, b in enumerate(self.blocks):  # the answers are read by step_wait
            if not self._armed[w]:  # an armed one steps the actions of its forward pass already (act_async)
                self._send(w, "step", actions[b[0] : b[-1] + 1])

    def step_wait(self) -> VecEnvStepReturn:
        answers = [self._answer(w) for w in range(self.n_workers)]
        for w in range(self.n_workers):
            if self._armed[w]:  # (forward, step): the forward's rows go into the batch's tensors
                result, answers[w] = answers[w]
                start, stop = self.blocks[w][0], self.blocks[w][-1] + 1
                for array, rows in zip(self._fill, result):
                    array[start:stop] = rows
                self._armed[w] = False
        self._fill = ()
        obs = np.concatenate([a[0] for a in answers])
        rews = np.concatenate([a[1] for a in answers])
        dones = np.concatenate([a[2] for a in answers])
        infos = [info for a in answers for info in a[3]]
        per: list[list] = [[] for _ in range(self.n_workers)]
        order = []
        for w, a in enumerate(answers):
            base = self.blocks[w][0]
            for k, info in a[4].items():
                self.reset_infos[base + k] = info
            for k in a[5]:
                order.append(base + k)
        for i in sorted(order):  # the finished envs' next goals, in env order
            w, k = self._where[i]
            per[w].append((k, None, self._options_with_goal(i, None)))
        if order:
            answers = self._call("reset", [p or None for p in per])
            for w, ans in enumerate(answers):
                for (k, _, _), (o, info) in zip(per[w], ans or []):
                    i = self.blocks[w][0] + k
                    obs[i] = o
                    self.reset_infos[i] = info
        return obs, rews, dones, infos

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        for conn in self._conns:
            try:
                conn.send(("close", None))
            except (BrokenPipeError, OSError):
                pass
        for p in self._procs[1:]:
            p.join(timeout=10)
            if p.is_alive():
                p.terminate()
        for conn in self._conns:
            conn.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        split = self._split(indices)
        return self._gather(indices, self._call("get_attr", [None if s is None else (attr_name, s) for s in split]))

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._call("set_attr", [None if s is None else (attr_name, value, s) for s in self._split(indices)])

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        split = self._split(indices)
        args = [None if s is None else (method_name, method_args, method_kwargs, s) for s in split]
        return self._gather(indices, self._call("env_method", args))

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        split = self._split(indices)
        return self._gather(indices, self._call("is_wrapped", [None if s is None else (wrapper_class, s) for s in split]))

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None] * self.num_envs

    def _get_indices(self, indices: VecEnvIndices) -> Iterable[int]:
        return list(super()._get_indices(indices))


class BlockForward:
    """``policy.forward`` in the blocks of a :class:`WorkerVecEnv`, for one ``collect_rollouts``:
    this process runs the forward pass of its own block while each worker runs its block's and
    steps its envs at once, instead of one pass over the whole batch here while the workers wait.

    Exact, or not used: a forward pass's rows do not depend on each other, but a matrix product
    over fewer rows may take another kernel and round otherwise (so a block's rows are padded to a
    multiple of :data:`PAD_ROWS`, which also keeps a block of one env on its own gSDE noise: SB3
    gives a single row the single noise matrix). So at the first call, and whenever gSDE's noise is
    redrawn, the whole batch's pass (``fast``) is computed and compared, bit for bit, with each
    block's pass on the same observations; only if every block matches are the weights and the
    noise sent to the workers and the next steps run in blocks (``self.exact``); that call
    returns the whole batch's pass. Deterministic calls, and every call after a failed check,
    are ``fast``'s. Needs gSDE (:meth:`WorkerVecEnv.rollout_forward` checks it): its noise is
    drawn at the start of a rollout, so the steps' actions draw no random numbers.

    A call in blocks returns its tensors with only this process's rows: the workers' rows are
    written into them when their answers arrive, in the vec env's next ``step_wait`` (one message
    per worker and step, with its step), and the next ``step`` ignores those rows of the actions it
    is given (each worker steps its own forward's actions, clipped as SB3's ``collect_rollouts``
    clips them). That is the order of ``collect_rollouts``: the forward, ``env.step`` with the
    clipped actions, then the callbacks and the rollout buffer read the forward's tensors.
    """

    def __init__(self, venv: WorkerVecEnv, policy: Any, fast: Callable[..., Any]) -> None:
        self.venv, self.policy, self.fast = venv, policy, fast
        self.spans = [(b[0], b[-1] + 1) for b in venv.blocks]
        self._synced: Any = None  # the exploration matrices the workers hold
        self.exact = False
        self.block_steps = 0  # steps run in blocks (for tests and profiles)

    def _block(self, obs: Any, w: int) -> tuple:
        """Block ``w``'s forward pass here, with its rows of the exploration matrices (as a worker holds them)."""
        dist = self.policy.action_dist
        start, stop = self.spans[w]
        matrices = dist.exploration_matrices
        dist.exploration_matrices = _pad_rows(matrices[start:stop])
        try:
            return tuple(x[: stop - start] for x in self.fast(_pad_rows(obs[start:stop])))
        finally:
            dist.exploration_matrices = matrices

    def _sync(self, obs: Any) -> tuple:
        import torch as th

        dist = self.policy.action_dist
        matrices = dist.exploration_matrices
        full = self.fast(obs)
        self._shapes = [(tuple(x.shape[1:]), x.dtype) for x in full]
        exact = len(matrices) == len(obs) == self.spans[-1][1]
        for w, (start, stop) in enumerate(self.spans):
            if not exact:
                break
            part = self._block(obs, w)
            exact = all(th.equal(a[start:stop], b) for a, b in zip(full, part))
        self.exact = exact
        self._synced = matrices
        if exact:
            bounds = (self.policy.action_space.low, self.policy.action_space.high)
            key = f"{type(self.policy).__qualname__} {sorted(map(str, self.policy._get_constructor_parameters().items()))}"
            mat = dist.exploration_mat.detach()  # (a pipe pickles no tensor that needs grad)
            noises = [(mat, _pad_rows(matrices[start:stop].detach().clone())) for start, stop in self.spans[1:]]
            self.venv.set_rollout_policy(policy_bytes(self.policy, key=key, bounds=bounds), noises)
        return full

    def __call__(self, obs: Any, deterministic: bool = False) -> tuple:
        import torch as th

        if deterministic:
            return self.fast(obs, deterministic)
        if self.policy.action_dist.exploration_matrices is not self._synced:
            return self._sync(obs)
        if not self.exact:
            return self.fast(obs)
        rows = obs.numpy()
        n, (start, stop) = len(obs), self.spans[0]
        out = tuple(th.zeros((n, *shape), dtype=dtype) for shape, dtype in self._shapes)
        self.venv.act_async([rows[a:b] for a, b in self.spans], [o.numpy() for o in out])  # views: filled in place
        for tensor, part in zip(out, self._block(obs, 0)):
            tensor[start:stop] = part
        self.block_steps += 1
        return out
