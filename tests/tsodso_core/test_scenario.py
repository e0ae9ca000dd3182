"""Scenario validation: one clear error naming the file, line and key; defaults resolved."""

from __future__ import annotations

import datetime as dt
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from tsodso_core.scenario import ScenarioError, dump_scenario, load_scenario, parse_override

pytestmark = pytest.mark.fast

REPO = Path(__file__).resolve().parents[2]
DEFAULT = REPO / "config" / "scenarios" / "default.yaml"


def _write(tmp_path: Path, text: str) -> Path:
    """Write a scenario into tmp_path; its relative case path still points at config/cases."""
    path = tmp_path / "s.yaml"
    path.write_text(text.replace("../cases/", f"{REPO}/config/cases/"))
    return path


def _error(path: Path, **overrides) -> str:
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, overrides)
    return str(info.value)


def test_bundled_scenarios_resolve() -> None:
    for path in sorted((REPO / "config" / "scenarios").glob("*.yaml")):
        sc = load_scenario(path)
        assert isinstance(sc["day"], dt.date) and sc["n_ticks"] == 96
        assert sc["run"]["pacing"] == "fast"
    sc = load_scenario(DEFAULT)
    assert sc["dso"]["feeder"] == "ieee33" and len(sc["dso"]["stations"]) == 2
    again = yaml.safe_load(dump_scenario(sc))
    assert again["day"] == sc["day"].isoformat() and again["dso"] == sc["dso"]


def test_run_security_is_signed_by_default_and_reads_a_bare_off(tmp_path: Path) -> None:
    assert load_scenario(DEFAULT)["run"]["security"] == "signed"
    path = _write(tmp_path, "name: x\nday: 2016-12-07\nrun:\n  security: off\n")
    assert load_scenario(path)["run"]["security"] == "off"  # YAML 1.1's false, as spelled
    assert load_scenario(DEFAULT, {"run.security": "off"})["run"]["security"] == "off"
    path = _write(tmp_path, "name: x\nday: 2016-12-07\nrun: {security: on}\n")
    assert "'run.security'" in _error(path)  # on is not an option (true is a boolean)
    keys = load_scenario(DEFAULT, {"run.keystore": "keys"})["run"]["keystore"]
    assert keys == str((DEFAULT.parent / "keys").resolve())  # relative to the scenario file


def test_unknown_key_names_line_and_allowed_keys(tmp_path: Path) -> None:
    path = _write(tmp_path, "name: x\nday: 2016-12-07\ndso:\n  feeder: ieee33\n  fedeer: 3\n")
    msg = _error(path)
    assert "line 5" in msg and "'dso.fedeer'" in msg and "unknown key" in msg
    assert "feeder" in msg  # the allowed keys are listed


def test_wrong_type_and_choice(tmp_path: Path) -> None:
    path = _write(tmp_path, "name: x\nday: 2016-12-07\nn_ticks: many\n")
    msg = _error(path)
    assert "line 3" in msg and "'n_ticks'" in msg and "integer" in msg
    path = _write(tmp_path, "name: x\nday: 2016-12-07\ndso: {feeder: ieee118}\n")
    assert "use one of ['ieee33', 'ieee69']" in _error(path)
    path = _write(tmp_path, "name: x\nday: 7 Dec\n")
    assert "YYYY-MM-DD" in _error(path)
    path = _write(tmp_path, "day: 2016-12-07\n")
    assert "'name': missing" in _error(path)


def test_bus_not_in_feeder_is_reported_with_its_line(tmp_path: Path) -> None:
    text = DEFAULT.read_text().replace(
        "{bus: 25, installed_kw: 400.0", "{bus: 40, installed_kw: 400.0"
    )
    path = _write(tmp_path, text)
    line = 1 + text.splitlines().index(next(x for x in text.splitlines() if "bus: 40" in x))
    msg = _error(path)
    assert f"line {line}" in msg and "dso.pv_units.2" in msg and "40" in msg
    assert "PV bus 40 is not in feeder ieee33 (buses 1..33)" in msg
    # The same bus is fine on the 69-bus feeder.
    assert (
        load_scenario(path, {"dso.feeder": "ieee69", "dso.stations": [], "dso.dg_units": []})[
            "dso"
        ]["feeder"]
        == "ieee69"
    )


def test_station_and_dg_entries_are_checked(tmp_path: Path) -> None:
    sc = yaml.safe_load(DEFAULT.read_text())
    sc["dso"]["stations"][1]["kind"] = "depot"
    path = _write(tmp_path, yaml.safe_dump(sc))
    assert "depot" in _error(path) and "dso.stations.1" in _error(path)
    sc = yaml.safe_load(DEFAULT.read_text())
    sc["dso"]["dg_units"][0]["p_max"] = 3
    path = _write(tmp_path, yaml.safe_dump(sc))
    assert "p_max" in _error(path)


def test_overrides_and_missing_file(tmp_path: Path) -> None:
    assert parse_override("dso.load_scale=2") == ("dso.load_scale", 2)
    sc = load_scenario(DEFAULT, {"n_ticks": 4, "run.pacing": "realtime"})
    assert sc["n_ticks"] == 4 and sc["run"]["pacing"] == "realtime"
    with pytest.raises(ScenarioError, match="above the maximum"):
        load_scenario(DEFAULT, {"n_ticks": 97})
    with pytest.raises(ScenarioError, match="does not exist"):
        load_scenario(tmp_path / "nope.yaml")
    with pytest.raises(ScenarioError, match="no '='"):
        parse_override("n_ticks")


@pytest.mark.parametrize("text, value", [("1e-4", 1e-4), ("3E-4", 3e-4), ("2.5e-1", 0.25)])
def test_a_number_with_an_exponent_is_a_number(tmp_path: Path, text: str, value: float) -> None:
    """YAML 1.1 (PyYAML) leaves 1e-4 a string; a number key takes it, from --set and files."""
    sc = load_scenario(DEFAULT, dict([parse_override(f"dso.load_scale={text}")]))
    assert sc["dso"]["load_scale"] == value
    raw = yaml.safe_load(DEFAULT.read_text())
    path = _write(tmp_path, yaml.safe_dump(raw).replace("load_scale: 1.0", f"load_scale: {text}"))
    assert load_scenario(path)["dso"]["load_scale"] == value
    with pytest.raises(ScenarioError, match="'1e-4x' is not a number"):
        load_scenario(DEFAULT, dict([parse_override("dso.load_scale=1e-4x")]))


def test_launcher_reports_a_bad_scenario_and_starts_nothing(tmp_path: Path) -> None:
    path = _write(tmp_path, "name: x\nday: 2016-12-07\nrun: {pacing: warp}\n")
    out_dir = tmp_path / "runs"
    proc = subprocess.run(
        [sys.executable, str(REPO / "scripts" / "launch.py"), str(path), "--out-dir", str(out_dir)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "line 3" in proc.stderr and "run.pacing" in proc.stderr and "warp" in proc.stderr
    assert not out_dir.exists()


def test_launcher_dry_run_prints_commands(tmp_path: Path) -> None:
    proc = subprocess.run(
        [
            sys.executable,
            str(REPO / "scripts" / "launch.py"),
            "--dry-run",
            "--ticks",
            "3",
            "--out-dir",
            str(tmp_path / "runs"),
        ],
        capture_output=True,
        text=True,
        timeout=120,  # the launcher imports the whole stack: slow on a loaded 2-core machine
    )
    assert proc.returncode == 0, proc.stderr
    assert "-m dso_node.node --ros-args -r __node:=dso_node --params-file" in proc.stdout
    assert "n_ticks: 3" in proc.stdout and "use_sim_time: true" in proc.stdout
    assert not (tmp_path / "runs").exists()


def _launch(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(REPO / "scripts" / "launch.py"), *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.parametrize("bad", ["2016-13-01", "2016-02-30", "yesterday"])
def test_a_bad_date_is_one_line_naming_the_key(tmp_path: Path, bad: str) -> None:
    with pytest.raises(ScenarioError, match=rf"key 'day': '{bad}' is not a date"):
        load_scenario(DEFAULT, dict([parse_override(f"day={bad}")]))
    path = _write(tmp_path, f"name: x\nday: {bad}\n")
    assert "line 2" in _error(path) and "'day'" in _error(path)
    proc = _launch("--set", f"day={bad}", "--out-dir", str(tmp_path / "runs"))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert "key 'day'" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_a_missing_starting_policy_fails_before_any_node_starts(tmp_path: Path) -> None:
    out_dir = tmp_path / "runs"
    proc = _launch("--set", "ev.policy=missing.pt", "--out-dir", str(out_dir))
    assert proc.returncode == 2, proc.stderr
    assert "ev.policy" in proc.stderr and "missing.pt" in proc.stderr
    assert "does not exist" in proc.stderr
    assert not out_dir.exists()  # no run folder: nothing was started
    proc = _launch("--set", "ev.policy=rule:nope", "--out-dir", str(out_dir), "--dry-run")
    assert proc.returncode == 2 and "unknown rule policy" in proc.stderr


def test_sections_are_registered_by_their_owners() -> None:
    from tsodso_core import scenario

    owners = scenario.exported_modules()
    assert "dso_node.scenario_section" in owners and "tso_node.scenario_section" in owners
    core_source = Path(scenario.__file__).read_text()
    for upper in ("dso_node", "tso_node", "ev_agents", "tsodso_env", "lapg_trainer"):
        assert upper not in core_source, f"the core names {upper}"
    sc = load_scenario(DEFAULT)
    assert list(sc)[:4] == ["name", "seed", "day", "n_ticks"] and "dso" in sc and "tso" in sc


def test_a_new_section_registers_without_editing_the_core(tmp_path: Path) -> None:
    from tsodso_core import scenario

    scenario.register_section(
        "demo_section",
        scenario.section("a test section", rate=scenario.Field(float, "a rate", default=1.0)),
    )
    try:
        path = _write(tmp_path, "name: x\nday: 2016-12-07\ndemo_section: {rate: 2}\n")
        assert load_scenario(path)["demo_section"] == {"rate": 2.0}
        bad = _write(tmp_path, "name: x\nday: 2016-12-07\ndemo_section: {rte: 2}\n")
        assert "'demo_section.rte'" in _error(bad)
    finally:
        scenario._SECTIONS.pop("demo_section")
