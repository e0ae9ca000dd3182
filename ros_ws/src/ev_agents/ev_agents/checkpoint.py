"""The policy checkpoint format (``save_policy``/``load_policy``) and the flat parameter vector
that ``PolicyParameters.msg`` and ``UploadInnovation.srv`` carry.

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
from .network import ACTION_LAYOUT, ActorCritic

CHECKPOINT_FORMAT = "tsodso-ev-policy"
CHECKPOINT_VERSION = 1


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
    if not p.is_file():
        raise PolicyFileError(f"policy file {p} does not exist; train one or fix the path")
    try:
        blob = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:
        # torch's own message advises weights_only=False, i.e. running the file's code: never.
        raise PolicyFileError(
            f"{p} is not a policy checkpoint written by save_policy ({type(exc).__name__} "
            "while reading it); refusing it — export the policy with "
            "ev_agents.checkpoint.save_policy"
        ) from None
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
