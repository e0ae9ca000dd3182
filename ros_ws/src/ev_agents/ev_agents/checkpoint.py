"""The policy checkpoint formats (``save_policy``/``load_policy`` for one shared network,
``save_policy_set``/``load_policy_set`` for one network per EV, as independent PPO trains) and
the flat parameter vector that ``PolicyParameters.msg`` and ``UploadInnovation.srv`` carry.

A checkpoint is ``{"format", "version", "state_dict", "metadata"}`` written with torch.save and
read with ``torch.load(weights_only=True)``. The flat vector is every tensor of
``parameter_layout(policy)`` (the trainable parameters, in ``named_parameters`` order) flattened
row-major and concatenated: the trainer and the hosts agree on tensor order by construction.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import io
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from tsodso_core.runfolder import atomic_write_bytes

from .dispatch import ACTION_DIM
from .network import (
    ACTION_LAYOUT,
    MIN_STD,
    ActorCritic,
    evaluate_stacked,
    normalise,
    raw_to_env_actions,
)
from .observation import check_obs

CHECKPOINT_FORMAT = "tsodso-ev-policy"
CHECKPOINT_VERSION = 1
POLICY_SET_FORMAT = "tsodso-ev-policy-set"
POLICY_SET_VERSION = 1


class PolicyFileError(ValueError):
    """A policy checkpoint is unreadable or does not fit what the caller expects."""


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
    meta = _network_meta(metadata, policy.obs_layout, policy.hidden_sizes, policy.min_std)
    meta["obs_normalisation"] = {
        "kind": "running_mean_var",
        "state_dict_keys": ["obs_norm.mean", "obs_norm.var", "obs_norm.count"],
        "clip": policy.obs_norm.clip,
        "epsilon": policy.obs_norm.eps,
        "count": float(policy.obs_norm.count),
    }
    state = {k: v.detach().cpu().clone() for k, v in policy.state_dict().items()}
    meta["state_dict_sha256"] = state_dict_sha256(state)
    return _write_blob(
        path,
        {
            "format": CHECKPOINT_FORMAT,
            "version": CHECKPOINT_VERSION,
            "state_dict": state,
            "metadata": meta,
        },
    )


def _network_meta(
    metadata: Mapping[str, Any],
    obs_layout: Sequence[str],
    hidden_sizes: Sequence[int],
    min_std: float,
) -> dict[str, Any]:
    """The caller's provenance (``scenario`` and ``training_command`` required) plus what both
    formats record of the network: layouts, sizes, std floor, action mapping, creation time."""
    missing = [k for k in _REQUIRED_META if k not in metadata]
    if missing:
        raise ValueError(f"policy metadata lacks {missing} (provenance of the checkpoint)")
    meta: dict[str, Any] = dict(metadata)
    meta.update(
        obs_layout=list(obs_layout),
        action_layout=list(ACTION_LAYOUT),
        obs_dim=len(obs_layout),
        act_dim=ACTION_DIM,
        hidden_sizes=[int(h) for h in hidden_sizes],
        min_std=float(min_std),
        action_mapping="u clipped to [-1,1]; a_fr=(u0+1)/2, a_p=u1, a_q=u2",
        created_utc=meta.get("created_utc")
        or dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
    )
    return meta


def _write_blob(path: str | os.PathLike[str], blob: dict[str, Any]) -> Path:
    """torch.save ``blob`` atomically, once its metadata is known to load with weights_only."""
    _check_plain(blob["metadata"], "metadata")
    buf = io.BytesIO()
    torch.save(blob, buf)
    return atomic_write_bytes(path, buf.getvalue())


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
    return _policy_from_blob(
        p, _read_blob(p), expected_obs_dim, expected_obs_layout, expected_act_dim
    )


def _read_blob(p: Path) -> Any:
    """The file's object, read with ``weights_only=True``; one clear error when it cannot be."""
    if not p.is_file():
        raise PolicyFileError(f"policy file {p} does not exist; train one or fix the path")
    try:
        return torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:
        # torch's own message advises weights_only=False, i.e. running the file's code: never.
        raise PolicyFileError(
            f"{p} is not a policy checkpoint written by save_policy ({type(exc).__name__} "
            "while reading it); refusing it — export the policy with "
            "ev_agents.checkpoint.save_policy"
        ) from None


def _min_std(meta: Mapping[str, Any]) -> float:
    """The std floor a file's networks were trained with (files before it was recorded: 1e-3)."""
    return float(meta.get("min_std", MIN_STD))


def _policy_from_blob(
    p: Path,
    blob: Any,
    expected_obs_dim: int | None,
    expected_obs_layout: Sequence[str] | None,
    expected_act_dim: int,
) -> ActorCritic:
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
        policy = ActorCritic(layout, tuple(meta["hidden_sizes"]), min_std=_min_std(meta))
    except (TypeError, ValueError) as exc:
        raise PolicyFileError(f"{p}: metadata describes no valid network ({exc})") from exc
    _check_tensors(p, state, policy.state_dict())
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
# a set of per-EV policies (independent PPO): one actor-critic per agent, stacked


class PolicySet:
    """One actor-critic per EV, acting all at once (one vmapped forward), in ``agent_ids`` order.

    ``act`` has the ``Policy`` interface of ``ev_agents.network``: observations (n, d) of exactly
    these agents, in this order, give their env actions (n, 3).
    """

    def __init__(
        self,
        obs_layout: Sequence[str],
        hidden_sizes: Sequence[int],
        agent_ids: Sequence[str],
        state: Mapping[str, torch.Tensor],
        metadata: Mapping[str, Any],
    ) -> None:
        self.model = ActorCritic(obs_layout, hidden_sizes, min_std=_min_std(metadata))
        self.obs_layout, self.obs_dim = self.model.obs_layout, self.model.obs_dim
        self.agent_ids = tuple(agent_ids)
        self.params = {k: state[k] for k, _ in self.model.named_parameters()}
        self.norm = {k: state[f"obs_norm.{k}"].to(torch.float64) for k in ("mean", "var", "count")}
        self.metadata = dict(metadata)

    def _normalised(self, o: torch.Tensor) -> torch.Tensor:
        """Each agent's observation (n, d) through its own running moments (raw where none)."""
        m = self.norm
        norm = self.model.obs_norm
        return normalise(o[:, None, :], m["mean"], m["var"], m["count"], norm.clip, norm.eps)[:, 0]

    def _mean_std(self, obs: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        o = torch.from_numpy(check_obs(obs, self.obs_dim))
        if o.shape[0] != len(self.agent_ids):
            raise ValueError(
                f"this policy set acts for {len(self.agent_ids)} EVs, got {o.shape[0]} observations"
            )
        mean, std, _ = evaluate_stacked(self.model, self.params, self._normalised(o)[:, None, :])
        return mean[:, 0], std[:, 0]

    @torch.inference_mode()
    def mean_std(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each EV's own Gaussian: mean and std of u (n, 3), float64."""
        mean, std = self._mean_std(obs)
        return mean.double().numpy(), std.double().numpy()

    @torch.inference_mode()
    def act(
        self, obs: np.ndarray, deterministic: bool = True, generator: torch.Generator | None = None
    ) -> np.ndarray:
        mean, std = self._mean_std(obs)
        if deterministic:
            u = mean
        else:
            if generator is None:
                raise ValueError("stochastic act needs a seeded torch.Generator (generator=...)")
            u = mean + std * torch.randn(mean.shape, generator=generator, dtype=mean.dtype)
        return raw_to_env_actions(u.double().numpy())


def save_policy_set(
    path: str | os.PathLike[str],
    agent_ids: Sequence[str],
    state: Mapping[str, torch.Tensor],
    obs_layout: Sequence[str],
    hidden_sizes: Sequence[int],
    metadata: Mapping[str, Any],
    min_std: float = MIN_STD,
) -> Path:
    """Write one actor-critic per agent: every ``ActorCritic.state_dict()`` tensor with a leading
    agent axis (``agent_ids`` order), with the provenance of ``save_policy``; atomically."""
    meta = _network_meta(metadata, obs_layout, hidden_sizes, min_std)
    ids = [str(a) for a in agent_ids]
    stacked = {k: v.detach().cpu().clone() for k, v in state.items()}
    _check_set_state(Path(path), stacked, len(ids), tuple(obs_layout), tuple(hidden_sizes))
    meta.update(n_agents=len(ids), state_dict_sha256=state_dict_sha256(stacked))
    return _write_blob(
        path,
        {
            "format": POLICY_SET_FORMAT,
            "version": POLICY_SET_VERSION,
            "agent_ids": ids,
            "state_dict": stacked,
            "metadata": meta,
        },
    )


def _check_set_state(
    p: Path, state: Mapping[str, Any], n: int, layout: tuple[str, ...], hidden: tuple[int, ...]
) -> None:
    try:
        want = ActorCritic(layout, hidden).state_dict()
    except (TypeError, ValueError) as exc:
        raise PolicyFileError(f"{p}: metadata describes no valid network ({exc})") from exc
    _check_tensors(p, state, want, lead=(n,))


def _check_tensors(
    p: Path, state: Mapping[str, Any], want: Mapping[str, torch.Tensor], lead: tuple[int, ...] = ()
) -> None:
    """``state`` has exactly ``want``'s keys, each a finite tensor of its shape (after ``lead``,
    the agent axis of a policy set)."""
    missing = sorted(set(want) - set(state))
    extra = sorted(set(state) - set(want))
    if missing or extra:
        raise PolicyFileError(
            f"{p}: state_dict keys differ (missing {missing}, unexpected {extra})"
        )
    for k, v in want.items():
        t, shape = state[k], (*lead, *v.shape)
        if not isinstance(t, torch.Tensor) or tuple(t.shape) != shape:
            got = tuple(t.shape) if isinstance(t, torch.Tensor) else type(t)
            raise PolicyFileError(f"{p}: tensor {k!r} has shape {got}, expected {shape}")
        if not torch.isfinite(t).all():
            raise PolicyFileError(f"{p}: tensor {k!r} contains NaN or inf")


def _policy_set_from_blob(
    p: Path,
    blob: dict[str, Any],
    agent_ids: Sequence[str] | None,
    expected_obs_layout: Sequence[str] | None,
) -> PolicySet:
    if blob.get("version") != POLICY_SET_VERSION:
        raise PolicyFileError(
            f"{p} has policy-set version {blob.get('version')!r}; this code reads "
            f"{POLICY_SET_VERSION}"
        )
    meta, state, ids = blob.get("metadata"), blob.get("state_dict"), blob.get("agent_ids")
    if not isinstance(meta, dict) or not isinstance(state, dict) or not isinstance(ids, list):
        raise PolicyFileError(f"{p} lacks its metadata, state_dict or agent_ids")
    for key in ("obs_layout", "hidden_sizes", "state_dict_sha256", *_REQUIRED_META):
        if key not in meta:
            raise PolicyFileError(f"{p}: metadata lacks {key!r}")
    layout = tuple(meta["obs_layout"])
    if expected_obs_layout is not None and layout != tuple(expected_obs_layout):
        raise PolicyFileError(
            f"{p} was trained on observation layout {list(layout)}, the caller uses "
            f"{list(expected_obs_layout)}"
        )
    _check_set_state(p, state, len(ids), layout, tuple(meta["hidden_sizes"]))
    if meta["state_dict_sha256"] != state_dict_sha256(state):
        raise PolicyFileError(
            f"{p}: the weights do not match the state_dict_sha256 in its "
            "metadata (the file was altered or damaged); re-export it"
        )
    want = list(ids) if agent_ids is None else [str(a) for a in agent_ids]
    missing = [a for a in want if a not in ids]
    if missing:
        raise PolicyFileError(
            f"{p} holds no policy for EVs {missing[:3]}{'…' if len(missing) > 3 else ''}: it was "
            "trained on another fleet; use it with the scenario it was trained on"
        )
    index = torch.as_tensor([ids.index(a) for a in want])
    sub = {k: v[index].clone() for k, v in state.items()}
    return PolicySet(layout, tuple(meta["hidden_sizes"]), want, sub, meta)


def load_policy_set(
    path: str | os.PathLike[str],
    agent_ids: Sequence[str] | None = None,
    expected_obs_layout: Sequence[str] | None = None,
) -> PolicySet:
    """Load a ``save_policy_set`` file for ``agent_ids`` (default all), in that order, checked."""
    p = Path(path)
    blob = _read_blob(p)
    if not isinstance(blob, dict) or blob.get("format") != POLICY_SET_FORMAT:
        raise PolicyFileError(f"{p} is not a {POLICY_SET_FORMAT!r} file (save_policy_set)")
    return _policy_set_from_blob(p, blob, agent_ids, expected_obs_layout)


def load_any_policy(
    path: str | os.PathLike[str],
    expected_obs_layout: Sequence[str] | None = None,
    agent_ids: Sequence[str] | None = None,
) -> ActorCritic | PolicySet:
    """A shared policy (``save_policy``) or a per-EV set (``save_policy_set``) for
    ``agent_ids``, whichever the file holds, read once and checked."""
    p = Path(path)
    blob = _read_blob(p)
    if isinstance(blob, dict) and blob.get("format") == POLICY_SET_FORMAT:
        return _policy_set_from_blob(p, blob, agent_ids, expected_obs_layout)
    return _policy_from_blob(p, blob, None, expected_obs_layout, ACTION_DIM)


# --------------------------------------------------------------------------------------------
# the flat parameter vector of PolicyParameters.msg and UploadInnovation.srv


def parameter_layout(policy: ActorCritic) -> list[tuple[str, tuple[int, ...]]]:
    """(name, shape) of every trainable tensor, in ``named_parameters`` order: the wire order."""
    return [(name, tuple(t.shape)) for name, t in policy.named_parameters()]


def flatten_parameters(
    tensors: Mapping[str, torch.Tensor] | ActorCritic,
    layout: Sequence[tuple[str, tuple[int, ...]]] | None = None,
) -> np.ndarray:
    """Concatenate trainable tensors (row-major) into one float32 vector in wire order.

    ``tensors`` is a policy (its parameters) or a mapping name → tensor (e.g. a gradient); with
    ``layout`` (from :func:`parameter_layout`) the vector follows it whatever the mapping's order.
    """
    if isinstance(tensors, ActorCritic):
        layout = parameter_layout(tensors) if layout is None else layout
        tensors = dict(tensors.named_parameters())
    names = [name for name, _ in layout] if layout is not None else list(tensors)
    parts = [tensors[name].detach().reshape(-1).to(torch.float32) for name in names]
    return torch.cat(parts).cpu().numpy() if parts else np.zeros(0, np.float32)


def unflatten_parameters(
    vector: Sequence[float] | np.ndarray, layout: Sequence[tuple[str, tuple[int, ...]]]
) -> dict[str, torch.Tensor]:
    """Split a flat vector back into named tensors of ``layout``; a wrong length raises."""
    v = torch.as_tensor(np.asarray(vector, dtype=np.float32))
    sizes = [int(np.prod(shape)) for _, shape in layout]
    if v.ndim != 1 or v.numel() != sum(sizes):
        raise ValueError(
            f"parameter vector has {v.numel()} values, the layout needs {sum(sizes)}; "
            "sender and receiver run policies of different shapes"
        )
    out, i = {}, 0
    for (name, shape), size in zip(layout, sizes, strict=True):
        out[name] = v[i : i + size].reshape(shape).clone()
        i += size
    return out


def load_flat_parameters(policy: ActorCritic, vector: Sequence[float] | np.ndarray) -> None:
    """Copy a flat vector (``PolicyParameters.parameters``) into the policy's parameters."""
    tensors = unflatten_parameters(vector, parameter_layout(policy))
    with torch.no_grad():
        for name, param in policy.named_parameters():
            param.copy_(tensors[name].to(param.dtype))
