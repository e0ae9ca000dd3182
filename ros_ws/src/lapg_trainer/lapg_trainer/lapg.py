"""The lazily aggregated policy gradient (LAPG) rule of Sec. IV.B, split into its two sides.

**Agent side** (:class:`LapgAgents`, held by the EV hosts in the live graph): each agent keeps the
gradient it uploaded last, ĝ_i. At iteration k it has its new gradient g_i^k = ∇̂L_i(θ^k) and
its innovation ℓ∇̂_i^k = g_i^k − ĝ_i (eq. lapg_update; the paper writes the gradient at θ^{k−1},
which is the last uploaded one when the agent uploaded at k−1 — LAPG's source keeps the last
*uploaded* one, and so do we). Agent i uploads (Condition 1, eq. condition) when

    ||ℓ∇̂_i^k||² ≥ ξ/(α²|I|²) Σ_{d=1}^{D} ||θ^{k+1−d} − θ^{k−d}||² + 6σ²,

tested on the *actor* innovation; the critic innovation travels with it (eqs. actor weight,
critic weight). It also uploads when it has skipped the last ``max_staleness`` (S) iterations,
and at its first iteration (the trainer holds nothing of it yet); those uploads are *forced*.

**Server side** (:class:`LapgServer`, the trainer): it holds ∇^{k−1}, adds the innovations of the
agents that uploaded, ∇^k = ∇^{k−1} + Σ_{i∈Ĩ^k} ℓ∇̂_i^k, so ∇^k = Σ_i ĝ_i, and feeds it to Adam
(actor rate α^θ, critic rate α^φ). It publishes the first term of the condition (the
"selection threshold" of PolicyParameters.msg); each agent adds its 6σ².

**Sum, not average.** The aggregate is the sum of the agents' gradients, as eqs. log_loss_each
and lapg_update write it, in DPPO and LA-DPPO alike. The 1/|I|² of the condition turns the
summed step back into a per-agent scale. (Adam is invariant to a constant factor on the
gradient up to its ε, so sum or mean gives the same steps.)

**DPPO** is this machinery with every agent uploading every iteration (``always_upload``). With
ξ = 0 and σ² = 0 the condition reads ||ℓ∇̂||² ≥ 0, always true, so LA-DPPO takes exactly the
same arithmetic path and equals DPPO bit for bit.

**σ² estimated** (``sigma2=None``). σ² is Lemma 2's bound on ||∇̂^{N,T}L_i − ∇^T L_i||², the
error of one agent's one-trajectory gradient. The agents of one charging-station group face the
same prices and draw their mobility independently from the same distributions, so within a
group their gradients are independent estimates of nearly the same mean: σ²_i is the sample
variance (1/(n_g − 1)) Σ_{j∈g} ||g_j − ḡ_g||² of agent i's group g at this iteration. It needs
only the group's own gradients, i.e. one EV host's agents (hosts serve one station group each).
A group of one agent uses the variance over all agents; one agent alone gets σ² = 0.
Differences between the agents of a group (battery, charger) inflate it a little, which errs
towards skipping; an innovation made of noise only has E||ℓ∇̂||² ≈ 2σ² < 6σ², so noise alone
does not trigger an upload, which is what the 6σ² term is for.

**Adam and Lemma 1.** Lemma 1 and the condition are derived for the plain step θ^{k+1} − θ^k =
α∇^k, where ||θ^{k+1−d} − θ^{k−d}||²/α² = ||∇^{k−d}||²: the first term compares an agent's
innovation with the recent aggregate gradient, in the same units. Adam's step is α·m̂/(√v̂ + ε),
about α per coordinate whatever the gradient's scale, so ||Δθ||²/α² counts (weighted) actor
coordinates instead: measured on 4 training days with 12 EVs it stayed at 1.9e4 whether the
rewards were scaled by 100 or by 1000, while the innovations² grew 100-fold (7.7e6 → 6.8e8).
Read as printed (``threshold_basis="step"``) the term is therefore a constant in gradient units
that the reward scale makes negligible or dominant at will — not what Lemma 1 intends. Our
default ``"gradient"`` reads the term as LAPG means it, ξ/|I|² Σ_d ||∇^{k−d}||² with the
aggregates Adam was fed; it scales with the innovations (upload share 0.62 at both reward
scales with σ² = 0). Both norms are logged every iteration (metrics.csv ``aggregate_sq_norm``,
``step_sq_norm_over_lr2``). With σ² estimated the 6σ² term, which scales with the gradients
too, dominates either way (100–400 times the ξ-term in those runs).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch

from .grads import FlatLayout, adam, is_actor, load_adam, row_sq_norms

ThresholdBasis = Literal["gradient", "step"]
# 5 strings (host, agent_id and the signature's run_id, payload_sha256, signature), k, array
# length, norm, n, bool
UPLOAD_FIXED_BYTES = 5 * (4 + 1) + 4 + 4 + 8 + 4 + 1
SIGNATURE_BYTES = 32 + 64 + 128  # run.security signed: run id, digest, signature (hex)


def upload_request_bytes(agent_id: str, n_values: int, host: str = "", signed: bool = True) -> int:
    """Bytes of one serialised UploadInnovation request (CDR, without alignment padding).

    string host and string agent_id (4-byte length + bytes + NUL each), uint32 iteration,
    float32[] innovation (4-byte length + 4 per value), float64 innovation_sq_norm, uint32
    n_samples, bool forced, and the signature's three strings: hex text when ``signed`` (the
    graph's default, run.security: signed), else empty.
    """
    sig = SIGNATURE_BYTES if signed else 0
    return (
        UPLOAD_FIXED_BYTES + sig + len(host.encode()) + len(agent_id.encode()) + 4 * int(n_values)
    )


@dataclass(frozen=True)
class LapgConfig:
    """D, ξ, σ² of eq. condition, the maximum staleness S and the threshold's basis."""

    d: int = 10
    xi: float = 0.1
    sigma2: float | None = None  # None: estimated per iteration (module docstring)
    max_staleness: int = 2
    threshold_basis: ThresholdBasis = "gradient"
    always_upload: bool = False  # DPPO: every agent uploads every iteration
    max_step_norm: float = 0.0  # largest ||θ^{k+1} − θ^k||/α of the actor (0: no bound)

    def __post_init__(self) -> None:
        if self.d < 1 or self.xi < 0 or self.max_staleness < 0:
            raise ValueError("LAPG needs D >= 1, xi >= 0 and max_staleness >= 0")
        if self.sigma2 is not None and self.sigma2 < 0:
            raise ValueError("sigma2 must be >= 0, or None to estimate it")
        if self.threshold_basis not in ("gradient", "step"):
            raise ValueError("threshold_basis must be 'gradient' or 'step'")
        if self.max_step_norm < 0:
            raise ValueError("max_step_norm must be >= 0 (0: no bound)")


@dataclass(frozen=True)
class Selection:
    """One iteration's decision of every agent, and what the uploading agents send."""

    upload: torch.Tensor  # (n,) bool: sends its innovation
    forced: torch.Tensor  # (n,) bool: sends although the condition failed (staleness, first)
    innovation_sq_norm: torch.Tensor  # (n,) float64, ||actor innovation||² of every agent
    threshold: float  # the server's part of the right-hand side
    sigma2: torch.Tensor  # (n,) float64, σ² used by each agent
    upload_actor: torch.Tensor  # (n_upload, P_actor) float32, g − ĝ of the uploaders
    upload_critic: torch.Tensor  # (n_upload, P_critic) float32

    @property
    def n_upload(self) -> int:
        return int(self.upload.sum())

    @property
    def n_skipped(self) -> int:
        return int((~self.upload).sum())

    @property
    def n_forced(self) -> int:
        return int(self.forced.sum())

    def uploads(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(actor, critic) innovations of the uploading agents, in agent order: the wire."""
        return self.upload_actor, self.upload_critic


def _row_sq_norms(x: torch.Tensor) -> torch.Tensor:
    """||x_i||² of every row, summed in x's dtype (no square root), as float64."""
    return row_sq_norms(x).double()


def within_group_sigma2(grads: torch.Tensor, groups: torch.Tensor) -> torch.Tensor:
    """σ²_i (n,) float64: sample variance of the gradients (n, P) within agent i's group.

    ||g_j − ḡ||² is expanded as ||g_j||² − 2 g_j·ḡ + ||ḡ||² (two matrix products instead of an
    (n, P) difference); float32 products, float64 sums: the relative error is ~1e-6 of ||g||².
    """
    n = grads.shape[0]
    if n < 2:
        return torch.zeros(n, dtype=torch.float64)
    n_groups = int(groups.max()) + 1
    onehot = torch.nn.functional.one_hot(groups, n_groups).to(grads.dtype)  # (n, G)
    counts = onehot.sum(0).double()
    means = (onehot.T @ grads) / counts.clamp(min=1.0).to(grads.dtype)[:, None]  # (G, P)
    sq = _row_sq_norms(grads)
    dots = (grads @ means.T).double().gather(1, groups[:, None])[:, 0]
    mean_sq = _row_sq_norms(means)[groups]
    dev = (sq - 2.0 * dots + mean_sq).clamp(min=0.0)
    ss = torch.zeros(n_groups, dtype=torch.float64).index_add_(0, groups, dev)
    var_group = ss / (counts - 1.0).clamp(min=1.0)
    total = _row_sq_norms(grads.sum(0, keepdim=True))[0] / n
    overall = (sq.sum() - total).clamp(min=0.0) / (n - 1)
    var_group = torch.where(counts > 1, var_group, overall)
    return var_group[groups]


class LapgAgents:
    """Agent side of LAPG for a set of agents: memories ĝ, staleness, selection, innovations.

    ``groups`` (n,) labels each agent's charging-station group for the σ² estimate. The state
    (``state_dict``) is all an EV host needs to keep between iterations.
    """

    def __init__(
        self,
        n_agents: int,
        layout: FlatLayout,
        config: LapgConfig,
        groups: Sequence[int] | np.ndarray | None = None,
    ) -> None:
        self.config = config
        self.layout = layout
        self.n = int(n_agents)
        g = np.zeros(self.n, dtype=np.int64) if groups is None else np.asarray(groups)
        if g.shape != (self.n,):
            raise ValueError(f"groups must have shape ({self.n},), got {g.shape}")
        self.groups = torch.as_tensor(g, dtype=torch.long)
        self.memory_actor = torch.zeros(self.n, layout.n_actor)
        self.memory_critic = torch.zeros(self.n, layout.n_critic)
        self.skips = torch.zeros(self.n, dtype=torch.long)  # consecutive skipped iterations
        self.has_uploaded = torch.zeros(self.n, dtype=torch.bool)

    def sigma2(self, actor_grads: torch.Tensor) -> torch.Tensor:
        """σ² of each agent: the configured value or the within-group estimate (n,)."""
        if self.config.sigma2 is not None:
            return torch.full((self.n,), float(self.config.sigma2), dtype=torch.float64)
        return within_group_sigma2(actor_grads, self.groups)

    def select(
        self, actor_grads: torch.Tensor, critic_grads: torch.Tensor, threshold: float
    ) -> Selection:
        """Innovations and Condition 1 (eq. condition) for every agent; memories unchanged."""
        self._check(actor_grads, critic_grads)
        innov_a = actor_grads - self.memory_actor
        sq = _row_sq_norms(innov_a)
        if self.config.always_upload:
            upload = torch.ones(self.n, dtype=torch.bool)
            forced = torch.zeros(self.n, dtype=torch.bool)
            sigma2 = torch.zeros(self.n, dtype=torch.float64)
        else:
            sigma2 = self.sigma2(actor_grads)
            passes = sq >= threshold + 6.0 * sigma2
            must = (self.skips >= self.config.max_staleness) | ~self.has_uploaded
            upload = passes | must
            forced = must & ~passes
        if bool(upload.all()):  # no row copies when everybody sends (DPPO)
            up_a, up_c = innov_a, critic_grads - self.memory_critic
        else:
            up_a = innov_a[upload]
            up_c = critic_grads[upload] - self.memory_critic[upload]
        return Selection(upload, forced, sq, float(threshold), sigma2, up_a, up_c)

    def commit(
        self, selection: Selection, actor_grads: torch.Tensor, critic_grads: torch.Tensor
    ) -> None:
        """After the uploads were accepted: ĝ_i ← g_i for uploaders, staleness counters.

        Takes ownership of the gradient tensors (when everybody uploads they become the
        memories without a copy): do not modify them afterwards.
        """
        up = selection.upload
        if bool(up.all()):
            self.memory_actor, self.memory_critic = actor_grads, critic_grads
        else:
            self.memory_actor[up] = actor_grads[up]
            self.memory_critic[up] = critic_grads[up]
        self.skips = torch.where(up, torch.zeros_like(self.skips), self.skips + 1)
        self.has_uploaded |= up

    def _check(self, actor_grads: torch.Tensor, critic_grads: torch.Tensor) -> None:
        if actor_grads.dtype != torch.float32 or critic_grads.dtype != torch.float32:
            raise ValueError("gradients must be float32 (the wire's type)")
        want_a, want_c = (self.n, self.layout.n_actor), (self.n, self.layout.n_critic)
        if tuple(actor_grads.shape) != want_a or tuple(critic_grads.shape) != want_c:
            raise ValueError(
                f"gradients must be {want_a} and {want_c}, got {tuple(actor_grads.shape)} and "
                f"{tuple(critic_grads.shape)}"
            )

    def state_dict(self) -> dict[str, Any]:
        return {
            "memory_actor": self.memory_actor.clone(),
            "memory_critic": self.memory_critic.clone(),
            "skips": self.skips.clone(),
            "has_uploaded": self.has_uploaded.clone(),
            "groups": self.groups.clone(),
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        if tuple(state["memory_actor"].shape) != tuple(self.memory_actor.shape):
            raise ValueError("LAPG memories were saved for another fleet or network")
        self.memory_actor = state["memory_actor"].clone()
        self.memory_critic = state["memory_critic"].clone()
        self.skips = state["skips"].clone()
        self.has_uploaded = state["has_uploaded"].clone()
        self.groups = state["groups"].clone()


@dataclass(frozen=True)
class StepInfo:
    """What one server step did: the norms both threshold bases read."""

    aggregate_sq_norm: float  # ||∇^k_actor||² fed to Adam
    step_sq_norm_over_lr2: float  # ||θ^{k+1} − θ^k||² / α²  (actor)


class LapgServer:
    """Server side: the aggregate ∇^k, the selection threshold and the Adam steps.

    ``params`` are the shared policy's trainable tensors by name (wire-order ``layout``). The
    aggregate is kept in float64 (innovations arrive as float32).
    """

    def __init__(
        self,
        params: Mapping[str, torch.nn.Parameter],
        layout: FlatLayout,
        n_agents: int,
        config: LapgConfig,
        actor_lr: float,
        critic_lr: float,
        adam_eps: float = 1e-8,
    ) -> None:
        self.layout, self.config, self.n_agents = layout, config, int(n_agents)
        self.params = dict(params)
        self.actor_lr = float(actor_lr)
        is_a = set(actor_names(layout))
        actor = [self.params[n] for n in layout.names if n in is_a]
        critic = [self.params[n] for n in layout.names if n not in is_a]
        self.actor_opt = adam(actor, actor_lr, adam_eps)
        self.critic_opt = adam(critic, critic_lr, adam_eps)
        self.aggregate_actor = torch.zeros(layout.n_actor, dtype=torch.float64)
        self.aggregate_critic = torch.zeros(layout.n_critic, dtype=torch.float64)
        self.history: list[float] = []  # last D values of the threshold basis, newest last
        self.n_steps = 0

    def set_actor_lr(self, lr: float) -> None:
        """The actor's Adam rate α from the next step on (``train.target_kl``)."""
        if not lr > 0:
            raise ValueError(f"the actor rate must be > 0, got {lr}")
        self.actor_lr = float(lr)
        for group in self.actor_opt.param_groups:
            group["lr"] = self.actor_lr

    def threshold(self) -> float:
        """ξ/(α²|I|²) Σ_{d=1}^{D} ||θ^{k+1−d} − θ^{k−d}||² (eq. condition, first term).

        With the gradient basis ||θ^{k+1−d} − θ^{k−d}||²/α² is read as ||∇^{k−d}||² (exact for
        a plain gradient step); with the step basis it is Adam's step as printed. Before any
        step the history is empty and the term is 0.
        """
        return self.config.xi * sum(self.history) / self.n_agents**2

    def receive(self, innovation_actor: torch.Tensor, innovation_critic: torch.Tensor) -> None:
        """∇ ← ∇ + Σ innovations (rows: uploading agents, float32 as on the wire).

        The rows are summed in float32 (pairwise, relative error ~1e-7), then added to the
        float64 aggregate; a different arrival order changes the result by rounding only.
        """
        if innovation_actor.shape[0]:
            self.aggregate_actor += innovation_actor.sum(0).double()
            self.aggregate_critic += innovation_critic.sum(0).double()

    def step(self) -> StepInfo:
        """One Adam step of actor and critic on the aggregate (a gradient of the losses)."""
        flat = torch.cat([self.aggregate_actor, self.aggregate_critic])
        grads = self.layout.unflatten(flat)
        before = self._actor_flat()
        for name, p in self.params.items():
            p.grad = grads[name].to(p.dtype).clone()
        self.actor_opt.step()
        self.critic_opt.step()
        for p in self.params.values():
            p.grad = None
        self._bound_step(before)
        step_sq = float((self._actor_flat() - before).pow(2).sum()) / self.actor_lr**2
        agg_sq = float(self.aggregate_actor.pow(2).sum())
        basis = agg_sq if self.config.threshold_basis == "gradient" else step_sq
        self.history = [*self.history, basis][-self.config.d :]
        self.n_steps += 1
        return StepInfo(agg_sq, step_sq)

    @torch.no_grad()
    def _bound_step(self, before: torch.Tensor) -> None:
        """Scale the actor's Adam step back to ||Δθ|| ≤ ``max_step_norm``·α (a trust region).

        Adam takes steps of ~α per parameter along any gradient that stays the same, whatever
        its size. The lazy aggregate ∇^k is mostly stale memories once few agents upload, so it
        changes little between iterations and Adam's steps grow towards α·√P (``algos``: what
        the bound was tried against; it is off by default). Adam's moments are kept as they are.
        """
        cap = self.config.max_step_norm
        if cap <= 0:
            return
        delta = self._actor_flat() - before
        norm = float(delta.norm()) / self.actor_lr
        if norm <= cap:
            return
        flat = before + delta * (cap / norm)
        pieces = self.layout.unflatten(
            torch.cat([flat, torch.zeros(self.layout.n_critic, dtype=flat.dtype)])
        )
        for name in actor_names(self.layout):
            self.params[name].copy_(pieces[name].to(self.params[name].dtype))

    def _actor_flat(self) -> torch.Tensor:
        names = actor_names(self.layout)
        return torch.cat([self.params[n].detach().double().reshape(-1) for n in names])

    def state_dict(self) -> dict[str, Any]:
        return {
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            "aggregate_actor": self.aggregate_actor.clone(),
            "aggregate_critic": self.aggregate_critic.clone(),
            "history": list(self.history),
            "n_steps": self.n_steps,
            "actor_lr": self.actor_lr,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        load_adam(self.actor_opt, state["actor_opt"])
        load_adam(self.critic_opt, state["critic_opt"])
        self.aggregate_actor = state["aggregate_actor"].clone()
        self.aggregate_critic = state["aggregate_critic"].clone()
        self.history = [float(h) for h in state["history"]]
        self.n_steps = int(state["n_steps"])
        # a checkpoint from before train.target_kl has the rate only in Adam's param groups
        self.set_actor_lr(float(state.get("actor_lr", self.actor_opt.param_groups[0]["lr"])))


def actor_names(layout: FlatLayout) -> list[str]:
    """The layout's actor tensor names (the leading part of the wire order)."""
    return [n for n in layout.names if is_actor(n)]
