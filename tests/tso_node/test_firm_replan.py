"""The TSO's second round with the EVs' firm reserve offer (tso_node.firm_replan).

Real solvers (Clarabel, and SCIP where the units must be re-committed) on the short window of
the synthetic fleet: whatever the EVs offer, the re-plan takes at most the offer from each agent,
and with exactly that delivered the nadir and RoCoF stay within their limits in every period.
"""

from __future__ import annotations

import numpy as np
import pytest
from small_scenario import SCENARIO
from tso_synthetic_fleet import DAY

from tso_node.firm_replan import floor_offer_kw, group_counts, replan_day_ahead
from tso_node.frequency import simulate_schedule_period
from tso_node.schedules import DayAheadProvider, ScheduleError
from tsodso_core.scenario import load_scenario

pytestmark = pytest.mark.fast

TOL_HZ = 1e-6


def _delivered_is_secure(result, fr_kw: np.ndarray, cohort: float) -> tuple[float, float]:
    """Lowest nadir minus its limit, and the largest RoCoF minus its limit, over the periods."""
    nadir, rocof = [], []
    for t in range(result.n_periods):
        tr = simulate_schedule_period(result, t, ev_delivered_kw=fr_kw[t], cohort_size=cohort)
        nadir.append(tr.nadir_hz - tr.nadir_limit_hz)
        rocof.append(tr.rocof_hz_per_s - tr.rocof_limit_hz_per_s)
    return min(nadir), max(rocof)


@pytest.mark.parametrize("share", [1.0, 0.5, 0.0])
def test_the_replan_takes_at_most_the_offer_and_stays_secure(
    case, short_forecast, short_result, share
):
    first = short_result
    assert first.ev_reserve_mw.max() > 1.0  # the EVs carry reserve in the first round
    offer = share * first.ev_reserve_kw
    res, report = replan_day_ahead(case, short_forecast, DAY, first, offer, mip_gap=1e-4)
    cohort = short_forecast.cohort_size
    # Each agent gets at most its offer, and the agents add up to the TSO's fleet reserve.
    assert (res.ev_reserve_kw <= offer + 1e-9).all()
    np.testing.assert_allclose(
        res.ev_reserve_kw.sum(1) * cohort / 1e3, res.ev_reserve_mw, atol=1e-6
    )
    np.testing.assert_allclose(report["offer_mw"], offer.sum(1) * cohort / 1e3, atol=1e-9)
    np.testing.assert_allclose(
        report["shortfall_mw"], first.ev_reserve_mw - np.asarray(report["offer_mw"]), atol=1e-9
    )
    # With just that delivered, the frequency is secure: the units cover what the EVs did not.
    nadir_margin, rocof_margin = _delivered_is_secure(res, res.ev_reserve_kw, cohort)
    assert nadir_margin >= -TOL_HZ and rocof_margin <= 1e-6
    # The first round's R̃ delivered in full is secure too; at half of it, it is not (the
    # shortfall this round exists for).
    if share == 1.0:
        assert not report["recommitted"]
        np.testing.assert_allclose(res.ev_reserve_kw, first.ev_reserve_kw, atol=1e-5)
        # No shortfall, no cap: the first round's prices, not a dual of a cap that binds exactly
        # at the first round's optimum (which once priced FR at 1,568 against 54 GBP/MW/h).
        # The first round stands as it is: a re-solve may land on another optimum of the same
        # cost, where the over-the-cap loop caps it and the dual is not unique (2016-12-03).
        np.testing.assert_array_equal(res.fr_price_gbp_per_mw_h, first.fr_price_gbp_per_mw_h)
        np.testing.assert_array_equal(res.lmp_gbp_per_mwh, first.lmp_gbp_per_mwh)
        assert report["replan_s"] == 0.0
    if share == 0.5:
        assert _delivered_is_secure(first, offer, cohort)[0] < -1e-3
    # The TSO keeps the cheaper of the commitment it had and a re-commitment for the shortfall.
    tried = [report["fixed_commitment_cost_gbp"], report.get("recommitted_cost_gbp")]
    assert ("recommitted_cost_gbp" in report) == (share < 1.0)  # only a shortfall re-commits
    cheapest = min(c for c in tried if c is not None)
    assert res.pricing_objective_gbp == pytest.approx(cheapest, rel=1e-12)
    # A re-commitment only starts units: every unit the first round committed stays on.
    assert (res.commitment >= first.commitment).all()
    # Less EV reserve costs the system at least as much, with the commitment kept.
    if not report["recommitted"]:
        assert res.pricing_objective_gbp >= first.pricing_objective_gbp - 1e-6 * abs(
            first.pricing_objective_gbp
        )
        np.testing.assert_array_equal(res.commitment, first.commitment)
    assert np.isfinite(res.lmp_gbp_per_mwh).all() and np.isfinite(res.fr_price_gbp_per_mw_h).all()


def test_an_offer_floored_a_little_past_the_resolution_is_all_of_r_tilde(
    case, short_forecast, short_result
):
    """Offers are floored to OFFER_RESOLUTION_KW and R̃ − floor(R̃) can exceed it by float error
    (2016-12-03 under declared: 5e-8 MW over the fleet): that is no shortfall, and the first
    round stands, prices and all."""
    from tso_node.firm_replan import OFFER_RESOLUTION_KW

    first = short_result
    offer = floor_offer_kw(first.ev_reserve_kw)
    t, i = np.argwhere(first.ev_reserve_kw > 1e-3)[0]
    offer[t, i] = first.ev_reserve_kw[t, i] - 1.5 * OFFER_RESOLUTION_KW
    res, report = replan_day_ahead(case, short_forecast, DAY, first, offer)
    assert report["replan_s"] == 0.0 and not report["recommitted"]
    np.testing.assert_array_equal(res.fr_price_gbp_per_mw_h, first.fr_price_gbp_per_mw_h)
    np.testing.assert_array_equal(res.ev_reserve_kw, first.ev_reserve_kw)


def test_a_zero_offer_is_covered_by_units_alone(case, short_forecast, short_result):
    res, report = replan_day_ahead(
        case, short_forecast, DAY, short_result, np.zeros_like(short_result.ev_reserve_kw)
    )
    assert (res.ev_reserve_kw == 0).all() and (res.ev_reserve_mw == 0).all()
    zero = np.zeros_like(res.ev_reserve_kw)
    nadir_margin, rocof_margin = _delivered_is_secure(res, zero, short_forecast.cohort_size)
    assert nadir_margin >= -TOL_HZ and rocof_margin <= 1e-6  # no EV responds, still secure
    assert report["offer_mw"] == [0.0] * short_result.n_periods


@pytest.mark.parametrize("share", [1.0, 0.5])
def test_a_backup_keeps_the_frequency_secure_when_the_evs_fall_short_by_it(
    case, short_forecast, short_result, share
):
    """tso.firm_backup_mw B: the units hold reserve against the EVs delivering up to
    b_t = min(B, offer_t) less than awarded, so the nadir and RoCoF hold with the award less b_t
    delivered, where without a backup a fleet delivering that much less is below the limit;
    the re-plan is made even for an offer of all of R̃."""
    first, cohort = short_result, short_forecast.cohort_size
    offer = share * first.ev_reserve_kw
    plain, _ = replan_day_ahead(case, short_forecast, DAY, first, offer, mip_gap=1e-4)
    b_mw = 0.5 * float(plain.ev_reserve_mw.max())
    res, report = replan_day_ahead(
        case, short_forecast, DAY, first, offer, mip_gap=1e-4, backup_mw=b_mw
    )
    backup = np.asarray(report["backup_mw"])
    np.testing.assert_allclose(backup, np.minimum(b_mw, report["offer_mw"]), atol=1e-12)
    assert report["replan_s"] > 0.0 and (res.ev_reserve_kw <= offer + 1e-9).all()

    def less_by_backup(result) -> np.ndarray:  # each agent short in proportion to its award
        total = result.ev_reserve_kw.sum(1, keepdims=True)
        keep = np.clip(1.0 - backup[:, None] * 1e3 / cohort / np.maximum(total, 1e-12), 0, 1)
        return result.ev_reserve_kw * keep

    nadir_margin, rocof_margin = _delivered_is_secure(res, less_by_backup(res), cohort)
    assert nadir_margin >= -TOL_HZ and rocof_margin <= 1e-6
    assert _delivered_is_secure(plain, less_by_backup(plain), cohort)[0] < -1e-3
    # The units' extra reserve costs the system: at least the plain re-plan's cost.
    assert res.pricing_objective_gbp >= plain.pricing_objective_gbp - 1e-6 * abs(
        plain.pricing_objective_gbp
    )
    with pytest.raises(ValueError, match="backup_mw"):
        replan_day_ahead(case, short_forecast, DAY, first, offer, backup_mw=-1.0)


def test_bad_offers_name_the_cause(case, short_forecast, short_result):
    r = short_result.ev_reserve_kw
    with pytest.raises(ValueError, match="shape"):
        replan_day_ahead(case, short_forecast, DAY, short_result, r[:-1])
    with pytest.raises(ValueError, match="finite"):
        replan_day_ahead(case, short_forecast, DAY, short_result, np.full_like(r, np.nan))
    with pytest.raises(ValueError, match="exceeds the first round"):
        replan_day_ahead(case, short_forecast, DAY, short_result, r + 1.0)


def test_offers_are_floored_and_counts_regrouped(case, short_result):
    a = np.array([[1.23456789, -1e-9, 2.0]])
    np.testing.assert_allclose(floor_offer_kw(a), [[1.234567, 0.0, 2.0]], atol=1e-12)
    assert (floor_offer_kw(a) <= np.maximum(a, 0)).all()
    counts = group_counts(case, short_result.commitment)
    assert counts.shape == (short_result.n_periods, len(case.units))
    assert counts.sum() == short_result.commitment.sum()


def test_the_offer_book_takes_each_hosts_offer_and_refuses_bad_ones():
    from tso_node.day_ahead import OfferBook

    book = OfferBook("2016-12-07", ("a", "b", "c"), 2)
    assert not book.complete and (book.offer_kw() == 0).all()
    assert book.add("h1", "2016-12-07", 2, ["a", "c"], [1.0, 2.0, 3.0, 4.0]) == ""
    assert book.offered() == {"a", "c"} and not book.complete
    np.testing.assert_array_equal(book.offer_kw(), [[1.0, 0.0, 2.0], [3.0, 0.0, 4.0]])
    assert "2016-12-08" in book.add("h2", "2016-12-08", 2, ["b"], [1.0, 1.0])
    assert "periods" in book.add("h2", "2016-12-07", 3, ["b"], [1.0, 1.0, 1.0])
    assert "periods" in book.add("h2", "2016-12-07", 2, ["b"], [1.0])
    assert "not in the schedule" in book.add("h2", "2016-12-07", 2, ["x"], [1.0, 1.0])
    assert "finite" in book.add("h2", "2016-12-07", 2, ["b"], [1.0, -1.0])
    assert not book.complete  # nothing refused was taken
    assert book.add("h1", "2016-12-07", 2, ["a", "c"], [0.5, 0.5, 0.5, 0.5]) == ""  # replaced
    assert book.add("h2", "2016-12-07", 2, ["b"], [7.0, 8.0]) == "" and book.complete
    np.testing.assert_array_equal(book.offer_kw(), [[0.5, 7.0, 0.5], [0.5, 8.0, 0.5]])


def test_the_scenario_s_backup_reaches_the_replan_key_only(tmp_path) -> None:
    """tso.firm_backup_mw is read by the provider the TSO node and the environment share; it
    keys the re-plan (another B, another cached re-plan) and leaves the first round's key as it
    was, and a negative B is one clear error."""

    def provider(b: float) -> DayAheadProvider:
        sc = load_scenario(SCENARIO, {"tso.firm_backup_mw": b})
        return DayAheadProvider.from_scenario(sc, cache_dir=tmp_path)

    none, five = provider(0.0), provider(5.0)
    assert (none.firm_backup_mw, five.firm_backup_mw) == (0.0, 5.0)
    offer = np.full((4, 3), 2.0)
    assert none.replan_key("k", offer) != five.replan_key("k", offer)
    assert five.replan_key("k", offer) == provider(5.0).replan_key("k", offer)
    assert none.solver_options == five.solver_options  # the first round's key is unchanged
    with pytest.raises(ScheduleError, match="firm_backup_mw"):
        DayAheadProvider(cache_dir=tmp_path, firm_backup_mw=-1.0)
