"""Hyperparameters of the PHER learner, as frozen, validated dataclasses.

Every field has a docstring (the string literal under it) that :mod:`pher_learner_node.params`
turns into CLI help, and every field is a scalar (int, float, bool, str or an Enum) so that it
maps 1:1 onto a ROS parameter named ``<section>.<field>`` (e.g. ``replay.alpha``).

Choice of defaults (FetchPush on a 2-core machine)
--------------------------------------------------
OpenAI baselines' single-worker HER defaults (3x256, batch 256, 2 envs, 40 updates per 2 episodes,
i.e. 0.4 updates of 256 samples per env step) are known not to solve FetchPush; with 19 MPI workers
the same update rule sees an *effective* batch of 19x256 = 4864 and learns. mrl reaches ~0.85 at
250k env steps with 3x512, batch 2000, 8 envs and one update per 16 env steps. What matters is a
large effective batch and roughly 100 replayed samples per collected transition, not many small
updates. A 3x512 network at batch 2000 costs ~15 GFLOP per update (~0.15 s on 2 AVX-512 cores), too
slow there, so the default is the compromise:

* 3x256 networks (baselines' width), batch 1024 (4x baselines, half of mrl);
* 4 envs in lockstep, 4 episodes per cycle (200 transitions), 20 updates per cycle, so
  0.1 updates and ~100 samples per env step (baselines 1-worker: 0.4 updates / ~100 samples);
* 25 cycles per epoch = 100 episodes = 5000 env steps, the same epoch size as baselines'
  single worker, so "epoch" in our plots means the same amount of experience as in the paper's.

``scripts/config_search.py`` checked them against four variants on FetchPush ``pher`` (twice or half
the updates, batch 512 with twice the updates, batch 256): none reached test success 0.9 in fewer
env steps or less wall-clock (docs/results/README.md, "config search").

The in-process FetchReach CI test overrides these with a smaller network and batch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum


class ConfigError(ValueError):
    """A hyperparameter is out of range or inconsistent; the message names the field."""


class ReplayMode(Enum):
    """How a training batch is drawn from the replay buffer.

    Notation: N stored transitions ``i = (episode e, step t)``; ``p_i = |δ_i| + ε`` the priority
    of transition i (``δ_i`` its last TD error); ``P(i) = p_i^α / Σ_j p_j^α``; ``k`` = ``replay_k``,
    ``future_p = 1 - 1/(1+k)``; "relabel" = HER *future*: replace the goal g of transition
    (e, t) by the achieved goal ``ag_{e,t'}`` with ``t' ~ U{t+1..T}`` and recompute
    ``r = compute_reward(ag_{e,t+1}, g')``. Importance weights ``w_i = (N P(i))^-β / max w``
    with β annealed linearly from β0 to 1 (β0 = 0 is the PHER paper's schedule); which rows the
    max runs over is stated per mode.

    The ``pher_weighted*`` modes are the hindsight-weighting variants (an ablation of PHER): all
    draw ``n_her ~ Binomial(B, future_p)`` hindsight rows from a second priority tree and differ
    only in how those rows are weighted or what the second tree's priorities are attached to.
    """

    UNIFORM = "uniform"
    """HER, uniform: ``i ~ U{1..N}``; each sample relabelled with probability future_p; w = 1
    (OpenAI baselines' behaviour)."""

    PER = "per"
    """Prioritized replay without relabelling: ``i ~ P(i)``, weight ``w_i`` normalized by the
    batch max, after the update ``p_i ← |δ_i| + ε``. New transitions get the maximum priority
    seen so far."""

    PHER = "pher"
    """The paper: ``i ~ P(i)`` over real transitions; a future_p fraction (Bernoulli per sample)
    is then relabelled. Real samples get ``w_i`` normalized by the max over the real rows,
    relabelled samples get w = 1. Only the real samples' TD errors update priorities:
    ``p_i ← |δ_i| + ε``."""

    PHER_WEIGHTED = "pher_weighted"
    """The proposed fix: relabelled transitions are weighted and prioritized too. Two priority
    trees over the same transitions: ``p^real_i`` (TD error of i with its own goal) and
    ``p^her_i`` (TD error of i's most recent hindsight replay). A batch of B holds
    ``n_her ~ Binomial(B, future_p)`` samples drawn from ``P^her(i) = (p^her_i)^α / Σ (p^her)^α``
    and relabelled, and ``B - n_her`` real samples drawn from ``P^real``. Each sample gets the IS
    weight of the distribution it was drawn from, ``w_i = (N P^src(i))^-β``, normalized by the
    max over the whole batch, and its |δ| updates the priority in its own tree. New transitions
    get the running max priority in both trees."""

    PHER_WEIGHTED_PER_TREE = "pher_weighted_per_tree"
    """pher_weighted with the IS weights normalized per tree: real rows by the max over the real
    rows, hindsight rows by the max over the hindsight rows, so neither kind's weights are scaled
    down by the other tree's spread."""

    PHER_WEIGHTED_HINDSIGHT_BETA0 = "pher_weighted_hindsight_beta0"
    """pher_weighted with β fixed at 0 for the hindsight rows: their priorities shape sampling
    only (w = 1, as in pher); real rows get ``(N P^real)^-β`` normalized by the max over the real
    rows. Both trees are updated as in pher_weighted."""

    PHER_WEIGHTED_PAIRS = "pher_weighted_pairs"
    """pher_weighted with the hindsight priority attached to a (transition, relabelled goal) pair
    instead of a transition: the hindsight tree has one leaf per ``(e, t, t')``, ``t < t' <= T``
    (``T(T+1)/2`` per episode), a hindsight row is drawn as a pair with probability ``P^her(e,t,t')``
    and gets the goal ``ag_{e,t'}``, and its |δ| updates that pair's leaf. Its IS weight corrects
    towards HER future's own distribution ``q(e,t,t') = 1 / (N (T - t))``:
    ``w = (P^her / q)^-β = (N (T - t) P^her)^-β``; real rows as in pher_weighted; normalized by
    the max over the whole batch. Costs a tree of ``T(T+1)/2`` leaves per stored episode."""

    NONE = "none"
    """No relabelling, uniform sampling, w = 1 (plain DDPG on sparse rewards; a control)."""

    @property
    def relabels(self) -> bool:
        """True where hindsight relabelling is used."""
        return self not in (ReplayMode.PER, ReplayMode.NONE)

    @property
    def prioritized(self) -> bool:
        """True where transitions are drawn from a sum tree and priorities are updated."""
        return self not in (ReplayMode.UNIFORM, ReplayMode.NONE)

    @property
    def hindsight_tree(self) -> bool:
        """True where relabelled rows are drawn from their own priority tree (the pher_weighted* modes)."""
        return self in (
            ReplayMode.PHER_WEIGHTED,
            ReplayMode.PHER_WEIGHTED_PER_TREE,
            ReplayMode.PHER_WEIGHTED_HINDSIGHT_BETA0,
            ReplayMode.PHER_WEIGHTED_PAIRS,
        )


class RelabelStrategy(Enum):
    """Which goals the hindsight rows of a batch get (``replay.relabel``; modes that relabel only).

    The modes of :class:`ReplayMode` draw a fraction ``h`` of each batch as hindsight rows
    (Bernoulli per row, or ``Binomial(B, h)`` from the hindsight tree); this strategy sets ``h`` and
    the goal each hindsight row gets. Every row's reward is then recomputed by the env's own
    ``compute_reward(ag_{e,t+1}, g', info)``.
    """

    FUTURE = "future"
    """HER *future* (the modes' "relabel"): ``h = future_p = 1 - 1/(1+k)``, ``k = replay_k``; each
    hindsight row gets ``ag_{e,t'}``, ``t' ~ U{t+1..T}`` of its own episode. Every run before the
    field existed."""

    FUTURE_ACTUAL = "future_actual"
    """mrl's ``futureactual``: ``h = future_fraction + actual_fraction`` (replay_k unused); a
    hindsight row gets another stored episode's desired goal (``g_{e',0}``, ``e'`` uniform over the
    stored episodes other than e) with probability ``actual_fraction / h``, else a future achieved
    goal as in FUTURE, so each row is future with probability future_fraction, "actual" with
    actual_fraction, real with the rest. The actual rows are hindsight rows like the future ones:
    w = 1 in pher; drawn, weighted and prioritized by the hindsight tree in the pher_weighted*
    modes (refused for pher_weighted_pairs, whose hindsight leaves are (t, t') future pairs).
    While fewer than two episodes are stored, the actual rows take a future goal instead."""


class MatmulPrecision(Enum):
    """Arithmetic of the learner update's matrix products (``ddpg.matmul_precision``).

    Whatever the setting, master weights, Adam moments, target networks, the polyak update, the
    losses and the TD errors stay float32: low-precision RL is known to fail through lost small
    updates (a polyak step of ``(1-polyak) (θ - θ')`` vanishes in bf16's 8-bit mantissa).
    Measured per-update costs are in docs/performance.md (``scripts/bench_replay.py``).
    """

    FP32 = "fp32"
    """float32 everywhere (MKL / oneDNN fp32 GEMMs); the reference, and every run before the
    field existed."""

    BF32 = "bf32"
    """float32 tensors, GEMMs through oneDNN with bf16 operands and float32 accumulation on AMX
    (``torch.backends.mkldnn.matmul.fp32_precision = "bf16"``, set for the update only and
    restored after it; a process-wide switch, so other threads' fp32 matmuls during an update
    take it too)."""

    BF16 = "bf16"
    """Per-layer mixed precision: the hidden layers run under CPU autocast (bf16 operands and
    activations, float32 accumulation in the AMX GEMMs), the output layers (N = 1 for the critic,
    N = action for the actor: 3x slower in bf16 and where Q and π are formed) run in float32 on
    float32 inputs. Gradients reach the float32 parameters as float32."""


class UpdatePath(Enum):
    """How the learner update forms its gradients (``ddpg.update_path``); both compute the same
    losses at the same ``ddpg.matmul_precision`` (tests/pher_learner_node/agent/test_fused_update.py)."""

    AUTOGRAD = "autograd"
    """torch autograd through the nn.Modules (the reference, and every run before the field existed)."""

    FUSED = "fused"
    """The MLP gradients written out by hand (:mod:`pher_learner_node.agent.fused_update`): no
    autograd graph, bf16 ReLU as an int16 clamp, oneDNN linear for the bf16 hidden layers."""


class TargetClip(Enum):
    """Which interval ``ddpg.clip_target`` clips the TD target ``y = r + γ Q'`` to.

    For rewards bounded by ``r_low <= r <= r_high``, the interval ``I = [r_low/(1-γ), r_high/(1-γ)]`` is the
    one the Bellman backup keeps: ``Q' ∈ I`` gives ``r + γ Q' ∈ [r_low + γ r_low/(1-γ), r_high + γ r_high/(1-γ)]
    = I``. So every true Q-value (the discounted return of any policy) lies in ``I``, and clipping to it only
    removes what the bootstrapped estimate overshoots. An infinite bound leaves that side open.
    """

    AUTO = "auto"
    """``I`` of the env's reward bounds (:func:`pher_sim_node.env_catalog.reward_bounds`: ``(-1, 0)`` for the
    paper's envs, so ``[-1/(1-γ), 0]``; ``(0, 1)`` for PointMaze's sparse reward, so ``[0, 1/(1-γ)]``); no clip
    when the bounds are unknown (a shaped reward)."""

    MINUS_ONE_ZERO = "minus_one_zero"
    """``[-1/(1-γ), 0]`` whatever the env: the range of a {-1, 0} reward. Every run recorded before the field
    trained a paper env, where ``auto`` gives this same interval, so such a record reads as ``auto``."""


def fastest_matmul_precision() -> MatmulPrecision:
    """``ddpg.matmul_precision``'s default on this CPU: BF16 where the CPU multiplies bf16 in hardware
    (AVX512-BF16 or AMX; :func:`~pher_learner_node.agent.native_bf16.native_bf16`), FP32 elsewhere.

    Without native bf16, oneDNN emulates it: on an AVX2-only AMD EPYC (2 threads; docs/performance.md,
    ``bench_replay.py --shapes``) a 1024×256×256 GEMM ran at 1 GFLOP/s on bf16 tensors against 159 in
    fp32, and the fused FetchPush update took 903 ms against 28.5-32.4 ms. A recorded config keeps
    the value it ran with, whatever CPU resumes it. Torch-free on x86-64 Linux (it reads the CPU flags).
    """
    from pher_learner_node.agent.native_bf16 import native_bf16

    return MatmulPrecision.BF16 if native_bf16() else MatmulPrecision.FP32


def _require(condition: bool, where: str, message: str) -> None:
    if not condition:
        raise ConfigError(f"{where}: {message}")


def _check_int(where: str, value: object, minimum: int) -> None:
    _require(
        isinstance(value, int) and not isinstance(value, bool) and value >= minimum,
        where,
        f"must be an int >= {minimum}, got {value!r}",
    )


def _check_float(where: str, value: object, low: float, high: float, *, low_open: bool = False) -> None:
    ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(float(value))
    if ok:
        number = float(value)  # type: ignore[arg-type]
        ok = (number > low if low_open else number >= low) and number <= high
    bracket = "(" if low_open else "["
    _require(ok, where, f"must be a finite number in {bracket}{low}, {high}], got {value!r}")


@dataclass(frozen=True)
class ReplayConfig:
    """Replay buffer and sampling."""

    mode: ReplayMode = ReplayMode.PHER
    """Sampling mode, see :class:`ReplayMode`."""
    capacity_transitions: int = 1_000_000
    """Buffer capacity in transitions; stored as ``capacity_transitions // T`` whole episodes."""
    replay_k: int = 4
    """HER ratio k: a fraction ``future_p = 1 - 1/(1+k)`` of each batch is relabelled (k=4 → 0.8)."""
    alpha: float = 0.6
    """Priority exponent α in ``P(i) = p_i^α / Σ p^α`` (Schaul et al.: 0.6)."""
    beta0: float = 0.4
    """Initial IS exponent β, annealed linearly to 1 (Schaul et al.: 0.4; the PHER paper: 0, so
    ``--replay.beta0 0`` gives its schedule, w = 1 at the first update)."""
    beta_annealing_updates: int = 25_000
    """Updates over which β goes linearly from beta0 to 1; 25k = a 50-epoch default run
    (50 epochs x 25 cycles x 20 updates)."""
    priority_epsilon: float = 1e-6
    """ε in ``p_i = |δ_i| + ε``, keeps every transition drawable."""
    relabel: RelabelStrategy = RelabelStrategy.FUTURE
    """Goals of the hindsight rows: future (HER future, replay_k's fraction) or future_actual
    (future_fraction future goals, actual_fraction other episodes' desired goals); see
    :class:`RelabelStrategy`."""
    future_fraction: float = 0.4
    """relabel future_actual only: fraction of each batch relabelled with a future achieved goal of
    its own episode (mrl's futureactual_2_2: 0.4). future_fraction + actual_fraction <= 1."""
    actual_fraction: float = 0.4
    """relabel future_actual only: fraction of each batch relabelled with the desired goal of another
    stored episode (mrl's futureactual_2_2: 0.4); the rest of the batch stays real."""

    def __post_init__(self) -> None:
        _require(isinstance(self.mode, ReplayMode), "replay.mode", f"must be a ReplayMode, got {self.mode!r}")
        _check_int("replay.capacity_transitions", self.capacity_transitions, 1)
        _check_int("replay.replay_k", self.replay_k, 0)
        _check_float("replay.alpha", self.alpha, 0.0, 10.0)
        _check_float("replay.beta0", self.beta0, 0.0, 1.0)
        _check_int("replay.beta_annealing_updates", self.beta_annealing_updates, 1)
        _check_float("replay.priority_epsilon", self.priority_epsilon, 0.0, 1.0, low_open=True)
        _require(isinstance(self.relabel, RelabelStrategy), "replay.relabel",
                 f"must be a RelabelStrategy, got {self.relabel!r}")  # fmt: skip
        _check_float("replay.future_fraction", self.future_fraction, 0.0, 1.0)
        _check_float("replay.actual_fraction", self.actual_fraction, 0.0, 1.0)
        _require(
            self.future_fraction + self.actual_fraction <= 1.0,
            "replay.actual_fraction",
            f"replay.future_fraction + replay.actual_fraction must be <= 1, got "
            f"{self.future_fraction!r} + {self.actual_fraction!r}",
        )
        _require(
            not (self.relabel is RelabelStrategy.FUTURE_ACTUAL and self.mode is ReplayMode.PHER_WEIGHTED_PAIRS),
            "replay.relabel",
            "future_actual is not defined for replay.mode pher_weighted_pairs (its hindsight tree's leaves are "
            "(t, t') future-goal pairs; another episode's goal has no leaf): use relabel future or another mode",
        )

    @property
    def future_p(self) -> float:
        """HER future's relabelled fraction for ``replay_k``: ``1 - 1/(1+k)``."""
        return 1.0 - 1.0 / (1.0 + self.replay_k)

    @property
    def hindsight_p(self) -> float:
        """Probability that a sample is a hindsight row: future_p (relabel future) or
        ``future_fraction + actual_fraction`` (future_actual)."""
        if self.relabel is RelabelStrategy.FUTURE_ACTUAL:
            return self.future_fraction + self.actual_fraction
        return self.future_p

    @property
    def actual_share(self) -> float:
        """Probability that a hindsight row gets another episode's desired goal rather than a future
        achieved goal: 0 (future) or ``actual_fraction / hindsight_p`` (future_actual; 0 when h = 0)."""
        if self.relabel is not RelabelStrategy.FUTURE_ACTUAL or self.hindsight_p == 0.0:
            return 0.0
        return self.actual_fraction / self.hindsight_p

    @property
    def future_goal_p(self) -> float:
        """Probability that a sample gets a future achieved goal: future_p or future_fraction."""
        return self.future_fraction if self.relabel is RelabelStrategy.FUTURE_ACTUAL else self.future_p

    def beta(self, updates: int) -> float:
        """β after ``updates`` updates: ``β0 + (1-β0) min(1, updates / beta_annealing_updates)``."""
        fraction = min(1.0, max(0, updates) / self.beta_annealing_updates)
        return self.beta0 + (1.0 - self.beta0) * fraction


@dataclass(frozen=True)
class NetworkConfig:
    """Actor and critic MLPs (same shape for both)."""

    hidden_size: int = 256
    """Units per hidden layer (baselines: 256; mrl: 512, 4x the cost)."""
    hidden_layers: int = 3
    """Number of hidden ReLU layers."""
    layer_norm: bool = False
    """LayerNorm after each hidden linear layer, before its ReLU, in actor and critic:
    ``h = relu(γ ⊙ (z - mean(z)) / sqrt(var(z) + ε) + β)`` over the layer's units, statistics in
    float32 at every ``ddpg.matmul_precision`` (mrl's layer-normed MLPs). False: plain ReLU layers,
    as every run before the field existed."""

    def __post_init__(self) -> None:
        _check_int("network.hidden_size", self.hidden_size, 1)
        _check_int("network.hidden_layers", self.hidden_layers, 1)
        _require(isinstance(self.layer_norm, bool), "network.layer_norm", f"must be a bool, got {self.layer_norm!r}")


@dataclass(frozen=True)
class DDPGConfig:
    """DDPG with the settings that make HER work (baselines)."""

    gamma: float = 0.98
    """Discount γ; targets are clipped to the env's return range (``[-1/(1-γ), 0]`` for rewards in {-1, 0})."""
    polyak: float = 0.95
    """Target update ``θ' ← polyak θ' + (1-polyak) θ``."""
    actor_lr: float = 1e-3
    """Adam learning rate of the actor."""
    critic_lr: float = 1e-3
    """Adam learning rate of the critic."""
    action_l2: float = 1.0
    """Weight of the actor's action penalty ``mean((π(s)/max_u)²)``."""
    observation_clip: float = 5.0
    """Normalized observations and goals are clipped to ``[-clip, clip]``."""
    normalizer_eps: float = 0.01
    """Lower bound of the normalizer's standard deviation."""
    batch_size: int = 1024
    """Transitions per update (see the module docstring for why 1024, not baselines' 256)."""
    target_update_interval: int = 20
    """Polyak-update the target networks every this many updates (baselines: once per cycle)."""
    clip_target: bool = True
    """Clip the TD target to the interval ``target_clip`` names (false: never clip)."""
    target_clip: TargetClip = TargetClip.AUTO
    """The clip interval: ``auto`` (from the env's reward bounds; none when unknown) or ``minus_one_zero``
    (``[-1/(1-γ), 0]``); see :class:`TargetClip`."""
    matmul_precision: MatmulPrecision = field(default_factory=fastest_matmul_precision)
    """Arithmetic of the update's matrix products: fp32, bf32 or bf16 (see :class:`MatmulPrecision`).
    The default is this CPU's fastest (:func:`fastest_matmul_precision`): bf16 where the CPU has
    native bf16 (it reproduced the fp32 FetchPush curves, docs/performance.md), fp32 elsewhere."""
    update_path: UpdatePath = UpdatePath.FUSED
    """How the gradients are formed: autograd or fused (see :class:`UpdatePath`; fused is the
    faster and passed the FetchPush learning check, docs/results/FetchPush-v4-bf16-fused)."""

    def __post_init__(self) -> None:
        _check_float("ddpg.gamma", self.gamma, 0.0, 1.0)
        _require(self.gamma < 1.0, "ddpg.gamma", f"must be < 1, got {self.gamma!r}")
        _check_float("ddpg.polyak", self.polyak, 0.0, 1.0)
        _check_float("ddpg.actor_lr", self.actor_lr, 0.0, 1.0, low_open=True)
        _check_float("ddpg.critic_lr", self.critic_lr, 0.0, 1.0, low_open=True)
        _check_float("ddpg.action_l2", self.action_l2, 0.0, 1e6)
        _check_float("ddpg.observation_clip", self.observation_clip, 0.0, 1e9, low_open=True)
        _check_float("ddpg.normalizer_eps", self.normalizer_eps, 0.0, 1e3, low_open=True)
        _check_int("ddpg.batch_size", self.batch_size, 1)
        _check_int("ddpg.target_update_interval", self.target_update_interval, 1)
        _require(isinstance(self.clip_target, bool), "ddpg.clip_target", f"must be a bool, got {self.clip_target!r}")
        _require(isinstance(self.target_clip, TargetClip), "ddpg.target_clip",
                 f"must be a TargetClip, got {self.target_clip!r}")  # fmt: skip
        _require(
            isinstance(self.matmul_precision, MatmulPrecision),
            "ddpg.matmul_precision",
            f"must be a MatmulPrecision, got {self.matmul_precision!r}",
        )
        _require(
            isinstance(self.update_path, UpdatePath),
            "ddpg.update_path",
            f"must be an UpdatePath, got {self.update_path!r}",
        )

    @property
    def target_range(self) -> tuple[float, float]:
        """``(-1/(1-γ), 0)``: the range of returns of a {-1, 0} reward."""
        return (-1.0 / (1.0 - self.gamma), 0.0)

    def target_bounds(self, reward_bounds: tuple[float, float] | None) -> tuple[float, float] | None:
        """The TD target's clip interval for rewards in ``reward_bounds`` (None: unknown), or None for no clip.

        ``(r_low/(1-γ), r_high/(1-γ))`` (see :class:`TargetClip`); for ``(-1, 0)`` exactly :attr:`target_range`."""
        if not self.clip_target:
            return None
        if self.target_clip is TargetClip.MINUS_ONE_ZERO:
            return self.target_range
        if reward_bounds is None:
            return None
        low, high = reward_bounds
        return (low / (1.0 - self.gamma), high / (1.0 - self.gamma))


@dataclass(frozen=True)
class ExplorationConfig:
    """Behaviour policy while training: ``a = clip(π(s) + noise_eps N(0,1)) `` replaced by a
    uniform random action with probability random_eps."""

    random_eps: float = 0.3
    """Probability of a uniform random action in [-1, 1]."""
    noise_eps: float = 0.2
    """Standard deviation of the Gaussian action noise (times max action 1)."""

    def __post_init__(self) -> None:
        _check_float("exploration.random_eps", self.random_eps, 0.0, 1.0)
        _check_float("exploration.noise_eps", self.noise_eps, 0.0, 10.0)


SPEED_ONLY_FIELDS = frozenset({"train.env_processes"})
"""Flat config fields that change how fast a run goes and never its numbers (bit for bit): a run
may resume with another value, and runs that differ only in them are runs of one config."""


TEST_SEED_OFFSET = 1_000_003


def seed_of_test_episode(train_seed: int, index: int) -> int:
    """The reset seed of test env ``index`` of a run with ``train.seed``: ``TEST_SEED_OFFSET + 1000 seed + index``,
    in process (train_local's test envs) and in the stack (its eval sims) alike, so test episodes never reuse a
    training seed."""
    return TEST_SEED_OFFSET + train_seed * 1000 + index


@dataclass(frozen=True)
class TrainConfig:
    """The in-process training loop (the ROS stack reuses env_id, seed and the update ratio)."""

    env_id: str = "FetchPush-v4"
    """Registered gymnasium goal env id (any goal env, see pher_sim_node.envs); ``MODULE:ID`` sets env_module too."""
    env_module: str = ""
    """Module imported before the env is made, so that it registers env_id (every process that makes the env
    imports it: sims, the learner, env workers, rollout workers); empty: none."""
    seed: int = 0
    """Seed of the learner's RNGs and of the environments."""
    epochs: int = 50
    """Epochs to train (defaults: 5000 env steps each, so 50 epochs = 250k env steps)."""
    cycles_per_epoch: int = 25
    """Collect-then-update cycles per epoch."""
    episodes_per_cycle: int = 4
    """Episodes collected per cycle; a multiple of num_envs."""
    num_envs: int = 4
    """Environments stepped in lockstep with batched actor inference."""
    updates_per_cycle: int = 20
    """Gradient updates per cycle."""
    test_episodes: int = 10
    """Deterministic test episodes per epoch (test success = mean final is_success)."""
    torch_threads: int = 1
    """torch.set_num_threads for updates and inference. 1 by default: on this 2-core machine other
    processes (sims, CI jobs) share the cores, and 2 OpenMP threads under load measured ~5-10x
    slower per update than 1 thread (scripts/bench_replay.py); use 2 only on an idle machine."""
    warmup_episodes: int = 0
    """Episodes of uniform random actions collected before the first cycle (0: none)."""
    overlap_updates: bool = False
    """train_local only (in the ROS stack the sims and the policy already run beside the learner):
    collect each cycle's episodes in a child process (:mod:`pher_learner_node.training.rollout_worker`) while
    this process runs the cycle's gradient updates (on a 2-core machine 1.7x the env steps/s).
    Cycle c then updates on the replay as it was before its own episodes (they are stored after
    both finish), instead of after them: the updates lag the data by one cycle (``episodes_per_cycle``
    episodes out of the whole buffer); the episodes are still collected with the actor of cycle
    c - 1's updates, as without overlap. A cycle that starts with an empty replay runs collect, then
    update. Deterministic and resumable bit for bit like the sequential loop (separate RNGs, stores
    after both finish), but a different trajectory from it. The child has its own torch settings
    (``torch_threads``; bf32's process-wide oneDNN switch does not reach it). Off by default: its
    FetchPush learning check plateaued lower (test success 0.75 against 0.91 over epochs 51-60,
    docs/results/FetchPush-v4-bf16-fused-overlap)."""

    env_processes: int = 1
    """train_local only: processes that step the lockstep envs (training and test), each a share
    of them at the same time (:mod:`pher_learner_node.training.env_workers`); 1 steps all of them in the
    trainer's process. The episodes are the same bit for bit for every value (same envs, seeds and
    RNGs), so it changes only the speed, and a run may resume with another value. FetchPush, 2 envs,
    1 torch thread: 398 -> 437-459 env steps/s with 2 (a lockstep step 1.8 -> 1.3 ms); no gain
    measured with 2 torch threads (docs/performance.md)."""

    def __post_init__(self) -> None:
        _require(isinstance(self.env_id, str) and bool(self.env_id), "train.env_id", f"empty: {self.env_id!r}")
        _require(isinstance(self.env_module, str), "train.env_module", f"must be a str, got {self.env_module!r}")
        module, colon, bare = self.env_id.rpartition(":")
        if colon:  # gymnasium's MODULE:ID form: kept as the two fields, so that env_id is always the bare id
            _require(bool(bare), "train.env_id", f"no id after the module in {self.env_id!r}")
            _require(not self.env_module or module in ("", self.env_module), "train.env_id",
                     f"names module {module!r}, train.env_module names {self.env_module!r}")  # fmt: skip
            object.__setattr__(self, "env_id", bare)
            object.__setattr__(self, "env_module", module or self.env_module)
        _check_int("train.env_processes", self.env_processes, 1)
        _require(isinstance(self.overlap_updates, bool), "train.overlap_updates",
                 f"must be a bool, got {self.overlap_updates!r}")  # fmt: skip
        _check_int("train.seed", self.seed, 0)
        _check_int("train.epochs", self.epochs, 1)
        _check_int("train.cycles_per_epoch", self.cycles_per_epoch, 1)
        _check_int("train.episodes_per_cycle", self.episodes_per_cycle, 1)
        _check_int("train.num_envs", self.num_envs, 1)
        _check_int("train.updates_per_cycle", self.updates_per_cycle, 0)
        _check_int("train.test_episodes", self.test_episodes, 0)
        _check_int("train.torch_threads", self.torch_threads, 1)
        _check_int("train.warmup_episodes", self.warmup_episodes, 0)
        _require(
            self.episodes_per_cycle % self.num_envs == 0,
            "train.episodes_per_cycle",
            f"must be a multiple of train.num_envs={self.num_envs}, got {self.episodes_per_cycle}",
        )

    @property
    def env_ref(self) -> str:
        """``MODULE:ID`` (or the bare id without a module): what the env factory and every env-id option take."""
        return f"{self.env_module}:{self.env_id}" if self.env_module else self.env_id


@dataclass(frozen=True)
class LearnerConfig:
    """Everything the learner needs; flat names are ``<section>.<field>``."""

    replay: ReplayConfig = field(default_factory=ReplayConfig)
    """Replay buffer and sampling."""
    network: NetworkConfig = field(default_factory=NetworkConfig)
    """Actor and critic shapes."""
    ddpg: DDPGConfig = field(default_factory=DDPGConfig)
    """DDPG update."""
    exploration: ExplorationConfig = field(default_factory=ExplorationConfig)
    """Behaviour policy noise."""
    train: TrainConfig = field(default_factory=TrainConfig)
    """Training loop."""

    def __post_init__(self) -> None:
        for name, cls in (
            ("replay", ReplayConfig),
            ("network", NetworkConfig),
            ("ddpg", DDPGConfig),
            ("exploration", ExplorationConfig),
            ("train", TrainConfig),
        ):
            _require(isinstance(getattr(self, name), cls), name, f"must be a {cls.__name__}")


RECORDED_BEFORE_FIELD: dict[str, str] = {
    "ddpg.matmul_precision": MatmulPrecision.FP32.value,
    "ddpg.update_path": UpdatePath.AUTOGRAD.value,
}
"""Flat values of fields whose default is not what older records ran with: a recorded config
(a checkpoint, a run's config.yaml, a stack's settings) that predates the field ran with this value,
not with today's default. :func:`pher_learner_node.params.unflatten_recorded` applies it."""
