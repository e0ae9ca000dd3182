"""Radial distribution feeders (IEEE 33-bus and 69-bus) read from maintained packages.

* ``ieee33``: Baran & Wu 33-bus feeder from ``pandapower.networks.case33bw()``. Its five tie lines
  (out of service in the case) are left out; the 32 in-service lines form the radial tree.
* ``ieee69``: Baran & Wu 69-bus feeder from the ``matpower`` package's ``data/case69.m``. That file
  states r, x in ohms and loads in kW and converts them with MATLAB code at its end
  (``r / (Vbase^2/Sbase)``, ``Pd / 1e3``); :func:`_read_case69` applies the same conversion.

Line data is not altered. Per-unit system: the case's own base, S_base = ``base_mva`` (10 MVA in
both cases) and V_base = ``base_kv`` (12.66 kV line-to-line), so Z_base = V_base²/S_base
(16.03 Ω) and I_base = S_base / (√3·V_base) (456 A).

Neither case carries a thermal rating (case33bw has ``max_i_ka = 99999``, case69 has
``rateA = 0``), so every branch gets the documented parameter ``default_ampacity_a``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from tsodso_core import matpower

FEEDERS = ("ieee33", "ieee69")

#: Uniform branch ampacity (A) used when the case has no rating. Reasoning: MV (11–13 kV)
#: overhead trunk conductors are rated a few hundred amperes; 400 A leaves the cases' own peak
#: (≈210 A at the root of ieee33, ≈225 A of ieee69) inside the limit and binds once the feeder
#: carries about twice its nominal load, so ampacity limits matter only in stressed ticks.
DEFAULT_AMPACITY_A = 400.0

#: case33bw's sentinel for "no limit" (kA); anything at or above this means "no rating".
_NO_RATING_KA = 1e4


class FeederError(ValueError):
    """A feeder name, bus number or array that does not fit the feeder."""


@dataclass(frozen=True, eq=False)
class Feeder:
    """A radial feeder in per unit on the case base (S_base = ``base_mva``, V_base = ``base_kv``).

    Buses are indexed 0..n-1 internally; ``bus_numbers[i]`` is the IEEE (1-based) number of
    index i. Branches are oriented away from the root: ``branch_from[j]`` is the parent (sending
    end) and ``branch_to[j]`` the child, and every non-root bus is the ``branch_to`` of exactly one
    branch. ``load_p_kw`` / ``load_q_kvar`` are the case's nominal loads (treated as peaks by the
    profiles module).
    """

    name: str
    bus_numbers: tuple[int, ...]
    base_kv: float
    base_mva: float
    root: int
    branch_from: np.ndarray
    branch_to: np.ndarray
    r_pu: np.ndarray
    x_pu: np.ndarray
    ampacity_a: np.ndarray
    ampacity_source: str
    load_p_kw: np.ndarray
    load_q_kvar: np.ndarray

    @property
    def n_bus(self) -> int:
        return len(self.bus_numbers)

    @property
    def n_branch(self) -> int:
        return len(self.branch_from)

    @property
    def root_bus(self) -> int:
        """IEEE number of the substation bus."""
        return self.bus_numbers[self.root]

    @property
    def base_kva(self) -> float:
        return self.base_mva * 1000.0

    @property
    def z_base_ohm(self) -> float:
        return self.base_kv**2 / self.base_mva

    @property
    def i_base_a(self) -> float:
        return self.base_mva * 1e6 / (math.sqrt(3.0) * self.base_kv * 1e3)

    @property
    def branch_from_bus(self) -> np.ndarray:
        return np.asarray(self.bus_numbers)[self.branch_from]

    @property
    def branch_to_bus(self) -> np.ndarray:
        return np.asarray(self.bus_numbers)[self.branch_to]

    @property
    def ampacity_pu(self) -> np.ndarray:
        return self.ampacity_a / self.i_base_a

    def bus_range_text(self) -> str:
        return f"buses {min(self.bus_numbers)}..{max(self.bus_numbers)}"

    def bus_index(self, bus: int, what: str = "bus") -> int:
        """0-based index of IEEE bus number ``bus``; a clear error if the feeder has no such bus."""
        try:
            b = int(bus)
        except (TypeError, ValueError):
            raise FeederError(
                f"{what} {bus!r} is not a bus number: use an integer IEEE bus number of feeder "
                f"{self.name} ({self.bus_range_text()})"
            ) from None
        if b != bus or b not in self._index_of:
            raise FeederError(
                f"{what} {bus} is not in feeder {self.name} ({self.bus_range_text()}): "
                "use a bus number of that case"
            )
        return self._index_of[b]

    @property
    def _index_of(self) -> dict[int, int]:
        cache = self.__dict__.get("_index_cache")
        if cache is None:
            cache = {b: i for i, b in enumerate(self.bus_numbers)}
            object.__setattr__(self, "_index_cache", cache)
        return cache

    def to_pandapower(
        self,
        p_inj_kw: np.ndarray | None = None,
        q_inj_kvar: np.ndarray | None = None,
        v_root_pu: float = 1.0,
    ) -> Any:
        """A pandapower net of this feeder (same r, x, ampacity) for power flows and ``runopp``.

        With ``p_inj_kw`` / ``q_inj_kvar`` (net injection per bus, + = into the grid) each bus gets
        one ``sgen`` of that injection; without them each bus gets its nominal case load. The root
        is an ``ext_grid`` at ``v_root_pu``. pandapower bus index i is feeder bus index i.
        """
        import pandapower as pp

        net = pp.create_empty_network(name=self.name, sn_mva=self.base_mva)
        for i, b in enumerate(self.bus_numbers):
            pp.create_bus(net, vn_kv=self.base_kv, name=str(b), index=i)
        z = self.z_base_ohm
        for j in range(self.n_branch):
            pp.create_line_from_parameters(
                net,
                from_bus=int(self.branch_from[j]),
                to_bus=int(self.branch_to[j]),
                length_km=1.0,
                r_ohm_per_km=float(self.r_pu[j] * z),
                x_ohm_per_km=float(self.x_pu[j] * z),
                c_nf_per_km=0.0,
                max_i_ka=float(self.ampacity_a[j] / 1000.0),
                name=f"{self.branch_from_bus[j]}-{self.branch_to_bus[j]}",
            )
        pp.create_ext_grid(net, bus=self.root, vm_pu=float(v_root_pu), va_degree=0.0)
        if p_inj_kw is None and q_inj_kvar is None:
            for i in range(self.n_bus):
                if self.load_p_kw[i] != 0.0 or self.load_q_kvar[i] != 0.0:
                    pp.create_load(
                        net,
                        bus=i,
                        p_mw=float(self.load_p_kw[i] / 1000.0),
                        q_mvar=float(self.load_q_kvar[i] / 1000.0),
                    )
        else:
            p = self.check_bus_array(p_inj_kw if p_inj_kw is not None else 0.0, "p_inj_kw")
            q = self.check_bus_array(q_inj_kvar if q_inj_kvar is not None else 0.0, "q_inj_kvar")
            for i in range(self.n_bus):
                if i == self.root:
                    continue
                pp.create_sgen(net, bus=i, p_mw=float(p[i] / 1000.0), q_mvar=float(q[i] / 1000.0))
        return net

    def check_bus_array(self, values: Any, name: str) -> np.ndarray:
        """``values`` as a finite float array of shape (n_bus,); a scalar is broadcast."""
        a = np.asarray(values, dtype=float)
        if a.ndim == 0:
            a = np.full(self.n_bus, float(a))
        if a.shape != (self.n_bus,):
            raise FeederError(
                f"{name} has shape {a.shape}, feeder {self.name} needs ({self.n_bus},): "
                "give one value per bus in IEEE bus order"
            )
        if not np.all(np.isfinite(a)):
            bad = [self.bus_numbers[i] for i in np.flatnonzero(~np.isfinite(a))]
            raise FeederError(f"{name} is not finite (NaN/inf) at buses {bad}: give finite values")
        return a


_CACHE: dict[tuple[str, float], Feeder] = {}


def load_feeder(name: str, default_ampacity_a: float = DEFAULT_AMPACITY_A) -> Feeder:
    """Load feeder ``name`` ("ieee33" | "ieee69") from its maintained package (cached)."""
    if name not in FEEDERS:
        raise FeederError(f"unknown feeder {name!r}: use one of {', '.join(FEEDERS)}")
    if not (default_ampacity_a > 0 and math.isfinite(default_ampacity_a)):
        raise FeederError(
            f"default_ampacity_a = {default_ampacity_a} must be a positive number of amperes"
        )
    key = (name, float(default_ampacity_a))
    if key not in _CACHE:
        reader = _read_case33bw if name == "ieee33" else _read_case69
        _CACHE[key] = reader(float(default_ampacity_a))
    return _CACHE[key]


def _read_case33bw(default_ampacity_a: float) -> Feeder:
    import pandapower.networks as pn

    net = pn.case33bw()
    base_mva = float(net.sn_mva)
    base_kv = float(net.bus.vn_kv.iloc[0])
    if not np.allclose(net.bus.vn_kv.to_numpy(), base_kv):
        raise FeederError("case33bw has more than one voltage level; this reader expects one")
    idx = net.bus.index.to_numpy()
    bus_numbers = tuple(int(i) + 1 for i in idx)  # pandapower index 0..32 = IEEE bus 1..33
    pos = {int(b): k for k, b in enumerate(idx)}
    lines = net.line[net.line.in_service]
    z_base = base_kv**2 / base_mva
    frm = np.array([pos[int(b)] for b in lines.from_bus])
    to = np.array([pos[int(b)] for b in lines.to_bus])
    par = lines.parallel.to_numpy(dtype=float)
    r_pu = (lines.r_ohm_per_km * lines.length_km).to_numpy(dtype=float) / par / z_base
    x_pu = (lines.x_ohm_per_km * lines.length_km).to_numpy(dtype=float) / par / z_base
    max_i_ka = lines.max_i_ka.to_numpy(dtype=float) * par
    if np.all(max_i_ka >= _NO_RATING_KA):
        ampacity_a = np.full(len(lines), default_ampacity_a)
        source = f"default {default_ampacity_a:g} A (case33bw has no rating)"
    else:
        ampacity_a = np.where(max_i_ka >= _NO_RATING_KA, default_ampacity_a, max_i_ka * 1000.0)
        source = "case33bw max_i_ka"
    load_p = np.zeros(len(idx))
    load_q = np.zeros(len(idx))
    for _, ld in net.load[net.load.in_service].iterrows():
        load_p[pos[int(ld.bus)]] += float(ld.p_mw * ld.scaling) * 1000.0
        load_q[pos[int(ld.bus)]] += float(ld.q_mvar * ld.scaling) * 1000.0
    root = pos[int(net.ext_grid.bus.iloc[0])]
    return _make_feeder(
        "ieee33", bus_numbers, base_kv, base_mva, root, frm, to, r_pu, x_pu, ampacity_a, source,
        load_p, load_q,
    )  # fmt: skip


def _read_case69(default_ampacity_a: float) -> Feeder:
    try:
        text = matpower.case_path("case69").read_text()
        mpc = matpower.read_case("case69")
        bus, branch = (
            matpower.matrix(mpc, "case69", "bus"),
            matpower.matrix(mpc, "case69", "branch"),
        )
    except matpower.MatpowerCaseError as exc:
        raise FeederError(str(exc)) from None
    base_mva = float(mpc["baseMVA"])
    # The file gives r, x in ohms and Pd, Qd in kW/kvar and converts them in code; make sure that
    # is still so before applying the same conversion.
    if "Vbase^2 / Sbase" not in text or "/ 1e3" not in text:
        raise FeederError("case69.m no longer states ohms and kW: update _read_case69")
    base_kv = float(bus[0, 9])
    bus_numbers = tuple(int(b) for b in bus[:, 0])
    pos = {b: k for k, b in enumerate(bus_numbers)}
    live = branch[:, 10] != 0
    branch = branch[live]
    z_base = base_kv**2 / base_mva
    frm = np.array([pos[int(b)] for b in branch[:, 0]])
    to = np.array([pos[int(b)] for b in branch[:, 1]])
    r_pu = branch[:, 2] / z_base
    x_pu = branch[:, 3] / z_base
    rate_a_mva = branch[:, 5]
    i_from_rate = rate_a_mva * 1e6 / (math.sqrt(3.0) * base_kv * 1e3)
    if np.all(rate_a_mva <= 0):
        ampacity_a = np.full(len(branch), default_ampacity_a)
        source = f"default {default_ampacity_a:g} A (case69 has no rating)"
    else:
        ampacity_a = np.where(rate_a_mva > 0, i_from_rate, default_ampacity_a)
        source = "case69 rateA"
    root_rows = np.flatnonzero(bus[:, 1] == 3)
    if len(root_rows) != 1:
        raise FeederError("case69.m must have exactly one reference (type 3) bus")
    return _make_feeder(
        "ieee69", bus_numbers, base_kv, base_mva, int(root_rows[0]), frm, to, r_pu, x_pu,
        ampacity_a, source, bus[:, 2].copy(), bus[:, 3].copy(),
    )  # fmt: skip


def _make_feeder(
    name: str,
    bus_numbers: tuple[int, ...],
    base_kv: float,
    base_mva: float,
    root: int,
    frm: np.ndarray,
    to: np.ndarray,
    r_pu: np.ndarray,
    x_pu: np.ndarray,
    ampacity_a: np.ndarray,
    ampacity_source: str,
    load_p_kw: np.ndarray,
    load_q_kvar: np.ndarray,
) -> Feeder:
    """Validate radiality and orient every branch from parent to child (root outwards)."""
    n = len(bus_numbers)
    m = len(frm)
    if m != n - 1:
        raise FeederError(
            f"feeder {name} has {n} buses and {m} in-service branches; a radial feeder needs "
            f"{n - 1}: check the case's branch status"
        )
    adj: list[list[tuple[int, int]]] = [[] for _ in range(n)]
    for j in range(m):
        adj[frm[j]].append((int(to[j]), j))
        adj[to[j]].append((int(frm[j]), j))
    parent_branch = np.full(n, -1)
    seen = np.zeros(n, dtype=bool)
    seen[root] = True
    queue = deque([root])
    new_from = frm.copy()
    new_to = to.copy()
    while queue:
        u = queue.popleft()
        for v, j in adj[u]:
            if seen[v]:
                continue
            seen[v] = True
            parent_branch[v] = j
            new_from[j], new_to[j] = u, v
            queue.append(v)
    if not seen.all():
        missing = [bus_numbers[i] for i in np.flatnonzero(~seen)]
        raise FeederError(f"feeder {name} is not connected: buses {missing} unreachable from root")
    for arr, what in ((r_pu, "r"), (x_pu, "x"), (ampacity_a, "ampacity")):
        if not np.all(np.isfinite(arr)) or np.any(arr < 0):
            raise FeederError(f"feeder {name} has a negative or non-finite branch {what}")
    return Feeder(
        name=name,
        bus_numbers=bus_numbers,
        base_kv=base_kv,
        base_mva=base_mva,
        root=root,
        branch_from=new_from.astype(np.int64),
        branch_to=new_to.astype(np.int64),
        r_pu=np.asarray(r_pu, dtype=float),
        x_pu=np.asarray(x_pu, dtype=float),
        ampacity_a=np.asarray(ampacity_a, dtype=float),
        ampacity_source=ampacity_source,
        load_p_kw=np.asarray(load_p_kw, dtype=float),
        load_q_kvar=np.asarray(load_q_kvar, dtype=float),
    )
