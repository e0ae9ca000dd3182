"""Rule-based EV policies with the same ``act`` interface as the trained network."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from .dispatch import ACTION_DIM
from .network import Policy
from .observation import OBS_LAYOUT, check_obs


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
        o = check_obs(obs, len(self.obs_layout))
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
        o = check_obs(obs, len(self.obs_layout)).astype(float)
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
