"""The shared EV policy: a Gaussian actor-critic MLP (paper Sec. V.A.3), its checkpoint format,
and rule-based baselines with the same ``act`` interface.

Observation layout (``OBS_LAYOUT``): the paper's o = [λP, λQ, λFR, R̃, E] (eq. observation), then
three documented extras that the action mapping makes decisive but the paper's observation hides:
``connected`` (0/1), ``hours_to_departure`` (0 if no departure is pending today) and
``energy_needed_kwh`` = [target − E]^+ (the departure guarantee overrides a_p as this nears the
full-power charging time). ``PAPER_OBS_LAYOUT`` is the paper's five features alone (PPO baseline).

Actions: the actor outputs a Gaussian in raw space u ∈ R³ with mean Tanh(·) ∈ (−1, 1) and
std Softplus(·) + 1e-3. Env actions are u clipped to [−1, 1], then a_fr = (u_fr + 1)/2 ∈ [0, 1];
a_p, a_q = u_p, u_q. Clipping (not a tanh squash of the sample) keeps the Gaussian log-prob of u
exact for PPO; the ratio is computed on u.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import math
import os
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from torch import nn

from .dispatch import ACTION_DIM, ACTION_HIGH, ACTION_LOW

OBS_LAYOUT: tuple[str, ...] = (
    "lmp_p_gbp_per_kwh",  # λP at the EV's bus (DSO)
    "lmp_q_gbp_per_kvarh",  # λQ at the EV's bus (DSO)
    "fr_price_gbp_per_kw_h",  # λFR (TSO, eq. dual_fr) per kW per hour
    "fr_scheduled_kw",  # R̃ scheduled to the EV this tick
    "energy_kwh",  # E
    "connected",  # A_{i,t} as 0/1
    "hours_to_departure",  # plugged-in hours left before today's departure, 0 if none
    "energy_needed_kwh",  # [target − E]^+ for the pending departure, 0 if none
)
PAPER_OBS_LAYOUT: tuple[str, ...] = OBS_LAYOUT[:5]
ACTION_LAYOUT: tuple[str, ...] = ("a_fr", "a_p", "a_q")
HIDDEN_SIZES: tuple[int, int] = (400, 300)
MIN_STD = 1e-3
INIT_STD = 0.5
OBS_CLIP = 10.0
CHECKPOINT_FORMAT = "tsodso-ev-policy"
CHECKPOINT_VERSION = 1


class PolicyFileError(ValueError):
    """A policy checkpoint is unreadable or does not fit what the caller expects."""


class Policy(Protocol):
    """What an EV host needs: batched actions in the env boxes."""

    obs_layout: tuple[str, ...]

    def act(
        self, obs: np.ndarray, deterministic: bool = True, generator: torch.Generator | None = None
    ) -> np.ndarray: ...


def build_observations(
    features: Mapping[str, np.ndarray | float], n: int, layout: Sequence[str] = OBS_LAYOUT
) -> np.ndarray:
    """Stack named per-EV features (arrays (n,) or scalars) into obs (n, len(layout))."""
    missing = [k for k in layout if k not in features]
    if missing:
        raise ValueError(f"observation features {missing} missing; layout is {list(layout)}")
    cols = []
    for k in layout:
        v = np.asarray(features[k], dtype=float)
        if v.ndim == 0:
            v = np.full(n, float(v))
        if v.shape != (n,):
            raise ValueError(f"observation feature {k!r} must have shape ({n},), got {v.shape}")
        cols.append(v)
    return np.stack(cols, axis=1) if cols else np.zeros((n, 0))


def raw_to_env_actions(raw: np.ndarray) -> np.ndarray:
    """Raw Gaussian actions u (n, 3) → env boxes: clip to [−1, 1], a_fr = (u_fr + 1)/2."""
    u = np.clip(np.asarray(raw, dtype=float), -1.0, 1.0)
    out = u.copy()
    out[:, 0] = 0.5 * (u[:, 0] + 1.0)
    return np.clip(out, ACTION_LOW, ACTION_HIGH)


def _check_obs(obs: np.ndarray, obs_dim: int) -> np.ndarray:
    a = np.asarray(obs, dtype=np.float32)
    if a.ndim != 2 or a.shape[1] != obs_dim:
        raise ValueError(f"obs must have shape (n, {obs_dim}), got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError("obs contains NaN or inf; check the observation features")
    return a


class RunningNorm(nn.Module):
    """Running mean/variance of observations (buffers, so they are saved in the state_dict)."""

    def __init__(self, dim: int, clip: float = OBS_CLIP, eps: float = 1e-8) -> None:
        super().__init__()
        self.clip, self.eps = clip, eps
        self.register_buffer("mean", torch.zeros(dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(dim, dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: np.ndarray | torch.Tensor) -> None:
        """Merge a batch (m, dim) into the running moments (Chan et al. parallel update)."""
        b = torch.as_tensor(np.asarray(x), dtype=torch.float64)
        if b.ndim != 2 or b.shape[1] != self.mean.shape[0] or b.shape[0] == 0:
            raise ValueError(f"update needs a batch (m>0, {self.mean.shape[0]}), got {b.shape}")
        m = float(b.shape[0])
        b_mean, b_var = b.mean(0), b.var(0, unbiased=False)
        n = float(self.count)
        tot = n + m
        delta = b_mean - self.mean
        self.mean += delta * (m / tot)
        self.var.copy_((self.var * n + b_var * m + delta.pow(2) * n * m / tot) / tot)
        self.count.fill_(tot)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if float(self.count) == 0.0:  # no statistics yet: identity
            return x
        z = (x.double() - self.mean) / torch.sqrt(self.var + self.eps)
        return z.clamp(-self.clip, self.clip).to(x.dtype)


def _mlp(sizes: Sequence[int]) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers += [nn.Linear(sizes[i], sizes[i + 1]), nn.Tanh()]
    return nn.Sequential(*layers)


@dataclass(frozen=True)
class PolicyStep:
    """One batched policy call for training: env actions, raw samples, log-probs, values."""

    actions: np.ndarray  # (n, 3) in the env boxes
    raw_actions: np.ndarray  # (n, 3) Gaussian samples u
    log_prob: np.ndarray  # (n,) log π(u|o), summed over the 3 dims
    value: np.ndarray  # (n,) critic V(o)


class ActorCritic(nn.Module):
    """Gaussian actor (Tanh mean, Softplus std) and critic, both MLPs with hidden 400 and 300.

    Hidden activations are Tanh (the paper names none; Tanh is the usual PPO choice). Weights are
    orthogonally initialised from a seeded ``torch.Generator`` (gain √2 hidden, 0.01 actor heads,
    1 critic head).
    """

    def __init__(
        self,
        obs_layout: Sequence[str] = OBS_LAYOUT,
        hidden_sizes: Sequence[int] = HIDDEN_SIZES,
        seed: int = 0,
    ) -> None:
        super().__init__()
        self.obs_layout = tuple(obs_layout)
        self.hidden_sizes = tuple(int(h) for h in hidden_sizes)
        if not self.obs_layout or len(set(self.obs_layout)) != len(self.obs_layout):
            raise ValueError("obs_layout must be a non-empty list of distinct feature names")
        if not self.hidden_sizes or min(self.hidden_sizes) < 1:
            raise ValueError("hidden_sizes must be positive layer widths, e.g. (400, 300)")
        self.obs_dim, self.act_dim = len(self.obs_layout), ACTION_DIM
        self.metadata: dict[str, Any] = {}
        sizes = (self.obs_dim, *self.hidden_sizes)
        self.obs_norm = RunningNorm(self.obs_dim)
        self.actor_body = _mlp(sizes)
        self.mean_head = nn.Linear(sizes[-1], self.act_dim)
        self.std_head = nn.Linear(sizes[-1], self.act_dim)
        self.critic = nn.Sequential(_mlp(sizes), nn.Linear(sizes[-1], 1))
        self._init_weights(seed)

    @torch.no_grad()
    def _init_weights(self, seed: int) -> None:
        g = torch.Generator().manual_seed(int(seed))
        for mod in [*self.actor_body, *self.critic[0]]:
            if isinstance(mod, nn.Linear):
                nn.init.orthogonal_(mod.weight, gain=math.sqrt(2.0), generator=g)
                nn.init.zeros_(mod.bias)
        for head, gain in ((self.mean_head, 0.01), (self.std_head, 0.01), (self.critic[1], 1.0)):
            nn.init.orthogonal_(head.weight, gain=gain, generator=g)
            nn.init.zeros_(head.bias)
        self.std_head.bias.fill_(math.log(math.expm1(INIT_STD - MIN_STD)))  # softplus⁻¹

    def actor(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean, std) of the Gaussian policy for raw (unnormalised) observations."""
        h = self.actor_body(self.obs_norm(obs))
        return torch.tanh(self.mean_head(h)), nn.functional.softplus(self.std_head(h)) + MIN_STD

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        """Critic V(o), shape (n,)."""
        return self.critic(self.obs_norm(obs)).squeeze(-1)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(mean, std, value) for a batch of raw (unnormalised) observations."""
        mean, std = self.actor(obs)
        return mean, std, self.value(obs)

    def evaluate(
        self, obs: torch.Tensor, raw_actions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(log π(u|o), entropy, V(o)) with gradients, for the PPO loss."""
        mean, std, value = self(obs)
        dist = torch.distributions.Normal(mean, std)
        return dist.log_prob(raw_actions).sum(-1), dist.entropy().sum(-1), value

    def _sample(
        self, o: torch.Tensor, generator: torch.Generator | None, deterministic: bool
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        mean, std = self.actor(o)
        if deterministic:
            return mean, mean, std
        if generator is None:
            raise ValueError("stochastic act needs a seeded torch.Generator (generator=...)")
        u = mean + std * torch.randn(mean.shape, generator=generator, dtype=mean.dtype)
        return u, mean, std

    @torch.inference_mode()
    def step(
        self, obs: np.ndarray, generator: torch.Generator | None, deterministic: bool = False
    ) -> PolicyStep:
        """Sample (or take the mean) for all EVs at once, with log-probs and values (training)."""
        o = torch.from_numpy(_check_obs(obs, self.obs_dim))
        u, mean, std = self._sample(o, generator, deterministic)
        logp = torch.distributions.Normal(mean, std).log_prob(u).sum(-1)
        raw = u.double().numpy()
        value = self.value(o).double().numpy()
        return PolicyStep(raw_to_env_actions(raw), raw, logp.double().numpy(), value)

    @torch.inference_mode()
    def act(
        self, obs: np.ndarray, deterministic: bool = True, generator: torch.Generator | None = None
    ) -> np.ndarray:
        """Actions (n, 3) in the env boxes for observations (n, obs_dim); actor only."""
        o = torch.from_numpy(_check_obs(obs, self.obs_dim))
        u, _, _ = self._sample(o, generator, deterministic)
        return raw_to_env_actions(u.double().numpy())


# --------------------------------------------------------------------------------------------
# checkpoints

_REQUIRED_META = ("scenario", "training_command")


def _check_plain(value: Any, where: str) -> None:
    """Metadata must be loadable with weights_only=True: plain str/num/bool/None/list/dict."""
    if value is None or isinstance(value, str | bool | int | float):
        return
    if isinstance(value, list | tuple):
        for i, v in enumerate(value):
            _check_plain(v, f"{where}[{i}]")
        return
    if isinstance(value, dict):
        for k, v in value.items():
            if not isinstance(k, str):
                raise ValueError(f"metadata key {where}.{k!r} must be a string")
            _check_plain(v, f"{where}.{k}")
        return
    raise ValueError(f"metadata {where} has type {type(value).__name__}; use str/number/list/dict")


def save_policy(
    path: str | os.PathLike[str], policy: ActorCritic, metadata: Mapping[str, Any]
) -> Path:
    """Write ``{"format", "version", "state_dict", "metadata"}`` with torch.save, atomically.

    ``metadata`` must name ``scenario`` and ``training_command``; layouts, hidden sizes,
    normalisation and the creation time (UTC, ISO 8601; pass ``created_utc`` to pin it, e.g. for
    byte-identical re-exports) are added from the policy. Returns the path written.
    """
    missing = [k for k in _REQUIRED_META if k not in metadata]
    if missing:
        raise ValueError(f"policy metadata lacks {missing} (provenance of the checkpoint)")
    meta: dict[str, Any] = dict(metadata)
    meta.update(
        obs_layout=list(policy.obs_layout),
        action_layout=list(ACTION_LAYOUT),
        obs_dim=policy.obs_dim,
        act_dim=policy.act_dim,
        hidden_sizes=list(policy.hidden_sizes),
        obs_normalisation={
            "kind": "running_mean_var",
            "state_dict_keys": ["obs_norm.mean", "obs_norm.var", "obs_norm.count"],
            "clip": policy.obs_norm.clip,
            "epsilon": policy.obs_norm.eps,
            "count": float(policy.obs_norm.count),
        },
        action_mapping="u clipped to [-1,1]; a_fr=(u0+1)/2, a_p=u1, a_q=u2",
        created_utc=meta.get("created_utc")
        or dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
    )
    state = {k: v.detach().cpu().clone() for k, v in policy.state_dict().items()}
    meta["state_dict_sha256"] = state_dict_sha256(state)
    _check_plain(meta, "metadata")
    blob = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "state_dict": state,
        "metadata": meta,
    }
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".policy-", suffix=".pt.tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            torch.save(blob, fh)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return target


def load_policy(
    path: str | os.PathLike[str],
    expected_obs_dim: int | None = None,
    expected_obs_layout: Sequence[str] | None = None,
    expected_act_dim: int = ACTION_DIM,
) -> ActorCritic:
    """Load a checkpoint written by ``save_policy`` (torch.load weights_only=True), checked.

    Raises ``PolicyFileError`` naming the cause if the file is missing, unreadable, of another
    format, or its layout, dimensions, keys or tensor shapes differ from what is expected.
    The returned policy carries the file's metadata in ``policy.metadata``.
    """
    p = Path(path)
    if not p.is_file():
        raise PolicyFileError(f"policy file {p} does not exist; train one or fix the path")
    try:
        blob = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise PolicyFileError(
            f"{p} is not a readable policy checkpoint ({type(exc).__name__}: "
            f"{str(exc).splitlines()[0] if str(exc) else ''}); write it with save_policy"
        ) from exc
    if not isinstance(blob, dict) or blob.get("format") != CHECKPOINT_FORMAT:
        raise PolicyFileError(f"{p} is not a {CHECKPOINT_FORMAT!r} checkpoint (save_policy)")
    if blob.get("version") != CHECKPOINT_VERSION:
        raise PolicyFileError(
            f"{p} has checkpoint version {blob.get('version')!r}; this code reads "
            f"{CHECKPOINT_VERSION}"
        )
    meta, state = blob.get("metadata"), blob.get("state_dict")
    if not isinstance(meta, dict) or not isinstance(state, dict):
        raise PolicyFileError(f"{p} lacks its metadata or state_dict")
    for key in ("obs_layout", "obs_dim", "act_dim", "hidden_sizes", *_REQUIRED_META):
        if key not in meta:
            raise PolicyFileError(f"{p}: metadata lacks {key!r}")
    layout = tuple(meta["obs_layout"])
    if len(layout) != meta["obs_dim"]:
        raise PolicyFileError(
            f"{p}: obs_layout has {len(layout)} names but obs_dim is {meta['obs_dim']}"
        )
    if expected_obs_dim is not None and meta["obs_dim"] != expected_obs_dim:
        raise PolicyFileError(
            f"{p} expects observations of {meta['obs_dim']} features, the caller has "
            f"{expected_obs_dim}; use a policy trained for this observation layout"
        )
    if expected_obs_layout is not None and layout != tuple(expected_obs_layout):
        raise PolicyFileError(
            f"{p} was trained on observation layout {list(layout)}, the caller uses "
            f"{list(expected_obs_layout)}"
        )
    if meta["act_dim"] != expected_act_dim:
        raise PolicyFileError(
            f"{p} has {meta['act_dim']} action dims, expected {expected_act_dim} (a_fr, a_p, a_q)"
        )
    try:
        policy = ActorCritic(layout, tuple(meta["hidden_sizes"]))
    except (TypeError, ValueError) as exc:
        raise PolicyFileError(f"{p}: metadata describes no valid network ({exc})") from exc
    want = policy.state_dict()
    missing = sorted(set(want) - set(state))
    extra = sorted(set(state) - set(want))
    if missing or extra:
        raise PolicyFileError(
            f"{p}: state_dict keys differ (missing {missing}, unexpected {extra})"
        )
    for k, v in want.items():
        if not isinstance(state[k], torch.Tensor) or tuple(state[k].shape) != tuple(v.shape):
            got = tuple(state[k].shape) if isinstance(state[k], torch.Tensor) else type(state[k])
            raise PolicyFileError(f"{p}: tensor {k!r} has shape {got}, expected {tuple(v.shape)}")
        if not torch.isfinite(state[k]).all():
            raise PolicyFileError(f"{p}: tensor {k!r} contains NaN or inf")
    if "state_dict_sha256" in meta and meta["state_dict_sha256"] != state_dict_sha256(state):
        raise PolicyFileError(
            f"{p}: the weights do not match the state_dict_sha256 in its "
            "metadata (the file was altered or damaged); re-export it"
        )
    policy.load_state_dict(state, strict=True)
    policy.metadata = dict(meta)
    policy.eval()
    return policy


def state_dict_sha256(state: Mapping[str, torch.Tensor]) -> str:
    """SHA-256 over the tensors (names, dtypes, shapes, bytes) in key order: the weights' id."""
    h = hashlib.sha256()
    for key in sorted(state):
        t = state[key].detach().cpu().contiguous()
        h.update(f"{key}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.numpy().tobytes())
    return h.hexdigest()


def policy_sha256(path: str | os.PathLike[str]) -> str:
    """Hex SHA-256 of the checkpoint file's bytes (published with every EvDispatch)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


# --------------------------------------------------------------------------------------------
# rule-based policies


def _layout_index(layout: Sequence[str], names: Sequence[str], who: str) -> list[int]:
    missing = [n for n in names if n not in layout]
    if missing:
        raise ValueError(f"{who} needs observation features {missing}; layout is {list(layout)}")
    return [list(layout).index(n) for n in names]


class UncoordinatedPolicy:
    """Charge at full power whenever plugged in; no FR, no Q (a_fr = 0, a_p = 1, a_q = 0)."""

    def __init__(self, obs_layout: Sequence[str] = OBS_LAYOUT) -> None:
        self.obs_layout = tuple(obs_layout)

    def act(
        self, obs: np.ndarray, deterministic: bool = True, generator: torch.Generator | None = None
    ) -> np.ndarray:
        o = _check_obs(obs, len(self.obs_layout))
        out = np.zeros((o.shape[0], ACTION_DIM))
        out[:, 1] = 1.0
        return out


class PriceFollowingPolicy:
    """Heuristic: charge when λP is low for the day, discharge when high, offer FR, follow λQ.

    - a_p = +1 if λP ≤ ``charge_below`` × reference, −1 if λP ≥ ``discharge_above`` × reference
      (and no energy is still needed for the departure), else 0. The reference is the mean of
      the day's prices given to ``set_day_prices`` (e.g. the day-ahead LMP at the feeder), or,
      until then, the running mean of all λP this policy has observed since ``reset``.
    - a_fr = 1 when λFR > 0 (offer all of R̃), else 0.
    - a_q = +1 (inject) if λQ > ``q_threshold``, −1 (absorb) if λQ < −``q_threshold``, else 0.
    The departure guarantee in the action mapping still overrides a_p where needed.
    """

    def __init__(
        self,
        obs_layout: Sequence[str] = OBS_LAYOUT,
        charge_below: float = 0.95,
        discharge_above: float = 1.15,
        q_threshold_gbp_per_kvarh: float = 1e-4,
    ) -> None:
        if not 0 < charge_below <= discharge_above:
            raise ValueError("need 0 < charge_below <= discharge_above (ratios to the day's mean)")
        self.obs_layout = tuple(obs_layout)
        self._ip, self._iq, self._ifr = _layout_index(
            self.obs_layout,
            ("lmp_p_gbp_per_kwh", "lmp_q_gbp_per_kvarh", "fr_price_gbp_per_kw_h"),
            "PriceFollowingPolicy",
        )
        self._ineed = (
            self.obs_layout.index("energy_needed_kwh")
            if "energy_needed_kwh" in self.obs_layout
            else None
        )
        self.charge_below, self.discharge_above = charge_below, discharge_above
        self.q_threshold = q_threshold_gbp_per_kvarh
        self.reset()

    def reset(self) -> None:
        """Forget the day's reference price (call at the start of a day)."""
        self._day_ref: float | None = None
        self._seen_sum, self._seen_n = 0.0, 0

    def set_day_prices(self, prices_gbp_per_kwh: np.ndarray | Sequence[float]) -> None:
        """Use the mean of the day's expected P-prices as the reference."""
        pr = np.asarray(prices_gbp_per_kwh, dtype=float)
        if pr.size == 0 or not np.isfinite(pr).all():
            raise ValueError("set_day_prices needs a non-empty array of finite prices")
        self._day_ref = float(pr.mean())

    def act(
        self, obs: np.ndarray, deterministic: bool = True, generator: torch.Generator | None = None
    ) -> np.ndarray:
        o = _check_obs(obs, len(self.obs_layout)).astype(float)
        lp, lq, lfr = o[:, self._ip], o[:, self._iq], o[:, self._ifr]
        if self._day_ref is None:
            self._seen_sum += float(lp.sum())
            self._seen_n += lp.size
        ref = self._day_ref if self._day_ref is not None else self._seen_sum / max(self._seen_n, 1)
        needed = o[:, self._ineed] if self._ineed is not None else np.zeros(len(o))
        # Ratios are applied to |ref| so a negative reference (PV surplus) still orders prices.
        low = ref - (1 - self.charge_below) * abs(ref)
        high = ref + (self.discharge_above - 1) * abs(ref)
        a_p = np.where(lp <= low, 1.0, np.where((lp >= high) & (needed <= 0), -1.0, 0.0))
        a_fr = (lfr > 0).astype(float)
        a_q = np.where(lq > self.q_threshold, 1.0, np.where(lq < -self.q_threshold, -1.0, 0.0))
        return np.stack([a_fr, a_p, a_q], axis=1)


RULE_POLICIES = {"uncoordinated": UncoordinatedPolicy, "price_following": PriceFollowingPolicy}


def make_rule_policy(name: str, obs_layout: Sequence[str] = OBS_LAYOUT, **kwargs: Any) -> Policy:
    """A rule-based policy by name: "uncoordinated" or "price_following"."""
    if name not in RULE_POLICIES:
        raise ValueError(f"unknown rule policy {name!r}; choose one of {sorted(RULE_POLICIES)}")
    return RULE_POLICIES[name](obs_layout, **kwargs)
