"""The scenario contract (DESIGN.md §6): every shipped scenario loads, and every kind of
bad input is refused with one line naming the key."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest
from helpers import SCENARIOS

from firmware_py.config import from_scenario
from firmware_py.failsafe import Failsafes
from protocol.scenario import (
    FAULT_KINDS,
    AcousticPartition,
    ControlGains,
    FailsafeTimeouts,
    KillAgent,
    ScenarioError,
    SearchParams,
    SensorDropout,
    load_scenario,
    parse_scenario,
    radius_for,
)

PAPER = (SCENARIOS / "paper.toml").read_text()

FAULT = '\n[[faults]]\nat_s = 10.0\nkind = "{kind}"\n{extra}\n'


def with_fault(kind: str, extra: str) -> str:
    return PAPER + FAULT.format(kind=kind, extra=extra)


def replace(old: str, new: str, count: int = 1) -> str:
    assert old in PAPER, old
    return PAPER.replace(old, new, count)


@pytest.mark.parametrize("name", sorted(p.name for p in SCENARIOS.glob("*.toml")))
def test_every_shipped_scenario_loads(name):
    sc = load_scenario(SCENARIOS / name)
    assert sc.robots and sc.targets


def test_paper_scenario_is_the_papers():
    sc = load_scenario(SCENARIOS / "paper.toml")
    assert [r.position_m for r in sc.robots] == [
        (10, 80, 10),
        (15, 70, 80),
        (80, 10, 80),
        (90, 10, 10),
        (30, 30, 30),
        (77, 28, 10),
    ]
    assert [t.position_m for t in sc.targets] == [(42, 53, 10), (73, 37, 50)]
    assert sc.world.size_m == (100, 100, 100)
    assert (sc.signal.notice, sc.signal.lock, sc.signal.dis_max_m) == (3.4, 50.0, 30.0)


def test_required_shipped_variants_exist():
    scs = [load_scenario(p) for p in SCENARIOS.glob("*.toml")]
    assert any(sc.obstacles for sc in scs)
    assert any(len(sc.robots) == 12 and len(sc.targets) == 4 for sc in scs)
    assert any(max(sc.world.size_m) == 200 for sc in scs)


def test_optional_tables_parse():
    sc = load_scenario(SCENARIOS / "paper-faults.toml")
    assert sc.acoustic is not None and sc.acoustic.profile == "micromodem-rate0"
    assert sc.acoustic.loss == 0.1
    assert sc.sensors.fix.rate_hz == 0.1 and sc.sensors.imu.rate_hz == 100.0  # default kept
    kinds = {f.__struct_config__.tag for f in sc.faults}
    assert (
        kinds
        == set(FAULT_KINDS)
        == {
            "kill_agent",
            "restart_agent",
            "acoustic_loss",
            "acoustic_partition",
            "acoustic_burst",
            "acoustic_delay",
            "acoustic_reorder",
            "acoustic_duplicate",
            "acoustic_corrupt",
            "can_loss",
            "sensor_dropout",
            "gcs_loss",
            "mesh_corrupt",
            "mesh_forge",
        }
    )
    part = next(f for f in sc.faults if isinstance(f, AcousticPartition))
    assert part.groups == [[1, 2, 3], [4, 5, 6]]
    assert isinstance(sc.faults[2], KillAgent) and sc.faults[2].robot == 5
    assert any(isinstance(f, SensorDropout) and f.sensor == "fix" for f in sc.faults)


def test_radii_implied_by_the_signal():
    sc = load_scenario(SCENARIOS / "paper.toml")
    assert radius_for(sc.signal.notice, sc.signal) == pytest.approx(100 / 3.4)
    assert radius_for(sc.signal.lock, sc.signal) == pytest.approx(2.0)


BAD = [
    # (id, text, key the message must name, words the problem must contain)
    ("unknown-top", "colour = 3\n" + PAPER, "colour", "unknown key"),
    (
        "unknown-nested",
        replace("lock = 50.0", "lock = 50.0\nlok = 1.0"),
        "signal.lok",
        "unknown key",
    ),
    ("missing-required", replace("lock = 50.0\n", ""), "signal.lock", "missing required"),
    ("missing-table", replace("[limits]\nmax_time_s = 3600.0\n", ""), "limits", "missing"),
    ("wrong-type", replace("i_max = 100.0", 'i_max = "lots"'), "signal.i_max", "expected float"),
    (
        "wrong-length",
        replace("size_m = [100.0, 100.0, 100.0]", "size_m = [100.0, 100.0]"),
        "world.size_m",
        "length 3",
    ),
    ("bool-not-int", replace("seed = 1", "seed = true"), "seed", "expected int"),
    (
        "negative-radius",
        PAPER + "\n[[obstacles]]\ncenter_m = [50.0, 50.0, 50.0]\nradius_m = -5.0\n",
        "obstacles[0].radius_m",
        "positive",
    ),
    (
        "robot-outside",
        replace("position_m = [10.0, 80.0, 10.0]", "position_m = [10.0, 180.0, 10.0]"),
        "robots[0].position_m",
        "outside the world",
    ),
    (
        "robot-above-surface",
        replace("position_m = [10.0, 80.0, 10.0]", "position_m = [10.0, 80.0, -1.0]"),
        "robots[0].position_m",
        "outside the world",
    ),
    (
        "target-outside",
        replace("position_m = [42.0, 53.0, 10.0]", "position_m = [42.0, 53.0, 101.0]"),
        "targets[0].position_m",
        "outside the world",
    ),
    ("duplicate-id", replace("id = 2", "id = 1"), "robots[1].id", "duplicate robot id 1"),
    ("id-zero", replace("id = 2", "id = 0"), "robots[1].id", "between 1 and 254"),
    ("lock-below-notice", replace("lock = 50.0", "lock = 3.0"), "signal.lock", "notice"),
    ("lock-equal-notice", replace("lock = 50.0", "lock = 3.4"), "signal.lock", "notice"),
    ("lock-unreachable", replace("lock = 50.0", "lock = 150.0"), "signal.lock", "never"),
    ("dis-order", replace("dis_max_m = 30.0", "dis_max_m = 0.5"), "signal.dis_max_m", "greater"),
    (
        "obstacle-contains-robot",
        PAPER + "\n[[obstacles]]\ncenter_m = [30.0, 30.0, 33.0]\nradius_m = 5.0\n",
        "obstacles[0]",
        "contains robots[4]",
    ),
    (
        "obstacle-contains-target",
        PAPER + "\n[[obstacles]]\ncenter_m = [70.0, 37.0, 50.0]\nradius_m = 5.0\n",
        "obstacles[0]",
        "contains targets[1]",
    ),
    (
        "robots-overlap",
        replace("position_m = [15.0, 70.0, 80.0]", "position_m = [10.0, 80.0, 10.1]"),
        "robots[1].position_m",
        "overlaps robots[0]",
    ),
    (
        "no-robots",
        "robots = []\n" + re.sub(r"\[\[robots\]\]\nid = \d+\nposition_m = .*\n", "", PAPER),
        "robots",
        "at least one",
    ),
    ("max-time", replace("max_time_s = 3600.0", "max_time_s = 0.0"), "limits.max_time_s", "pos"),
    ("nan", replace("i_max = 100.0", "i_max = nan"), "signal.i_max", "positive"),
    (
        "acoustic-profile",
        PAPER + '\n[acoustic]\nprofile = "walkie-talkie"\n',
        "acoustic.profile",
        "micromodem-rate0",
    ),
    ("acoustic-loss", PAPER + '\n[acoustic]\nprofile = "s2c"\nloss = 1.5\n', "acoustic.loss", "0"),
    (
        "acoustic-mac",
        PAPER + '\n[acoustic]\nprofile = "s2c"\nmac = "fdma"\n',
        "acoustic.mac",
        "tdma",
    ),
    (
        "acoustic-frame-too-small",
        PAPER + '\n[acoustic]\nprofile = "nanomodem"\nframe_bytes = 16\n',
        "acoustic.frame_bytes",
        "the largest frame",
    ),
    (
        "world-too-big",
        replace("size_m = [100.0, 100.0, 100.0]", "size_m = [100.0, 100.0, 800.0]"),
        "world.size_m[2]",
        "acoustic frames",
    ),
    (
        "origin-off-the-earth",
        replace(
            "size_m = [100.0, 100.0, 100.0]",
            "size_m = [100.0, 100.0, 100.0]\norigin_deg = [91.0, 10.0]",
        ),
        "world.origin_deg",
        "latitude",
    ),
    (
        "origin-nan",
        replace(
            "size_m = [100.0, 100.0, 100.0]",
            "size_m = [100.0, 100.0, 100.0]\norigin_deg = [nan, 10.0]",
        ),
        "world.origin_deg",
        "finite",
    ),
    ("acoustic-missing-profile", PAPER + "\n[acoustic]\nloss = 0.1\n", "acoustic.profile", "miss"),
    (
        "model-negative",
        PAPER + "\n[robot_model]\nmass_kg = -1.0\n",
        "robot_model.mass_kg",
        "positive",
    ),
    (
        "model-unknown",
        PAPER + "\n[robot_model]\nwheels = 4\n",
        "robot_model.wheels",
        "unknown key",
    ),
    (
        "sensor-rate",
        PAPER + "\n[sensors.imu]\nrate_hz = 0.0\n",
        "sensors.imu.rate_hz",
        "positive",
    ),
    (
        "sensor-noise",
        PAPER + "\n[sensors.depth]\nnoise_m = -0.1\n",
        "sensors.depth.noise_m",
        "zero or more",
    ),
    ("fault-kind", with_fault("meteor", "robot = 1"), "faults[0].kind", "kill_agent"),
    ("fault-no-kind", PAPER + "\n[[faults]]\nat_s = 1.0\nrobot = 1\n", "faults[0].kind", "miss"),
    ("fault-missing-robot", with_fault("kill_agent", ""), "faults[0].robot", "missing required"),
    ("fault-no-such-robot", with_fault("kill_agent", "robot = 9"), "faults[0].robot", "no robot"),
    (
        "fault-extra-key",
        with_fault("kill_agent", "robot = 1\nrate = 0.5"),
        "faults[0].rate",
        "unknown key",
    ),
    (
        "fault-rate",
        with_fault("acoustic_loss", "duration_s = 5.0\nrate = 2.0"),
        "faults[0].rate",
        "between 0 and 1",
    ),
    (
        "fault-duration",
        with_fault("can_loss", "robot = 1\nduration_s = -5.0\nrate = 0.2"),
        "faults[0].duration_s",
        "positive",
    ),
    (
        "fault-late",
        PAPER + '\n[[faults]]\nat_s = 4000.0\nkind = "kill_agent"\nrobot = 1\n',
        "faults[0].at_s",
        "max_time_s",
    ),
    (
        "partition-overlap",
        with_fault("acoustic_partition", "duration_s = 5.0\ngroups = [[1, 2], [2, 3]]"),
        "faults[0].groups[1]",
        "more than one group",
    ),
    (
        "partition-one-group",
        with_fault("acoustic_partition", "duration_s = 5.0\ngroups = [[1, 2]]"),
        "faults[0].groups",
        "two groups",
    ),
    (
        "burst-probability",
        with_fault("acoustic_burst", "duration_s = 5.0\np_gb = 2.0\np_bg = 0.5"),
        "faults[0].p_gb",
        "between 0 and 1",
    ),
    (
        "mesh-rate",
        with_fault("mesh_corrupt", "robot = 1\nduration_s = 5.0\nrate_hz = 0.0"),
        "faults[0].rate_hz",
        "positive",
    ),
    (
        "gcs-loss-duration",
        with_fault("gcs_loss", "duration_s = 0.0"),
        "faults[0].duration_s",
        "positive",
    ),
    (
        "delay-negative",
        with_fault("acoustic_delay", "duration_s = 5.0\ndelay_s = -1.0"),
        "faults[0].delay_s",
        "zero or more",
    ),
    (
        "corrupt-bits",
        with_fault("acoustic_corrupt", "duration_s = 5.0\nrate = 0.1\nbits = 0"),
        "faults[0].bits",
        "at least 1",
    ),
    (
        "dropout-sensor",
        with_fault("sensor_dropout", 'robot = 1\nduration_s = 5.0\nsensor = "gps"'),
        "faults[0].sensor",
        "intensity",
    ),
    (
        "search-unknown",
        PAPER + "\n[search]\nalliance = 3\n",
        "search.alliance",
        "unknown key",
    ),
    (
        "search-type",
        PAPER + '\n[search]\nalliance_size = "three"\n',
        "search.alliance_size",
        "expected int",
    ),
    ("search-count", PAPER + "\n[search]\nalliance_size = 0\n", "search.alliance_size", "least 1"),
    ("search-float-count", PAPER + "\n[search]\nlimit = 2.5\n", "search.limit", "expected int"),
    ("search-negative", PAPER + "\n[search]\nbid_window_s = -1.0\n", "search.bid_window_s", "pos"),
    ("search-fraction", PAPER + "\n[search]\nt_decay = 1.5\n", "search.t_decay", "between 0"),
    (
        "search-non-negative",
        PAPER + "\n[search]\npeer_goal_fraction = -0.5\n",
        "search.peer_goal_fraction",
        "zero or more",
    ),
    (
        "search-step-order",
        PAPER + "\n[search]\nstep_min_m = 20.0\n",
        "search.step_max_m",
        "search.step_min_m",
    ),
    (
        "control-unknown",
        PAPER + "\n[control]\nkp = 1.0\n",
        "control.kp",
        "unknown key",
    ),
    (
        "control-fraction",
        PAPER + "\n[control]\nforce_fraction = 2.0\n",
        "control.force_fraction",
        "between 0 and 1",
    ),
    (
        "control-negative",
        PAPER + "\n[control]\nvelocity_bandwidth_rad_s = 0.0\n",
        "control.velocity_bandwidth_rad_s",
        "positive",
    ),
    (
        "failsafe-unknown",
        PAPER + "\n[failsafe]\ngcs_lost_s = 5.0\n",
        "failsafe.gcs_lost_s",
        "unknown key",
    ),
    (
        "failsafe-zero",
        PAPER + "\n[failsafe]\nekf_timeout_s = 0.0\n",
        "failsafe.ekf_timeout_s",
        "positive",
    ),
    (
        "failsafe-inf",
        PAPER + "\n[failsafe]\nstall_timeout_s = inf\n",
        "failsafe.stall_timeout_s",
        "finite",
    ),
]


@pytest.mark.parametrize(("text", "key", "words"), [b[1:] for b in BAD], ids=[b[0] for b in BAD])
def test_rejections_name_the_key(text, key, words):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, "case.toml")
    err = info.value
    assert err.key == key, str(err)
    line = str(err)
    assert "\n" not in line
    assert line.startswith(f"case.toml: {key}: "), line
    assert words in line, line


def test_settings_tables_default_to_the_code_defaults_and_reach_their_users():
    """[search], [control] and [failsafe] set what the brain, the controller and the
    failsafes use; absent, they are the defaults the README's figures were made with."""
    plain = parse_scenario(PAPER)
    assert plain.search == SearchParams()
    assert plain.control == ControlGains()
    assert plain.failsafe == FailsafeTimeouts()
    text = PAPER + (
        "\n[search]\nalliance_size = 2\nbid_window_s = 5.0\n"
        "\n[control]\nrise_speed_m_s = 0.1\n"
        "\n[failsafe]\ngcs_lost_timeout_s = 8.0\n"
    )
    sc = parse_scenario(text)
    assert (sc.search.alliance_size, sc.search.bid_window_s) == (2, 5.0)
    assert sc.search.step_min_m == SearchParams().step_min_m
    assert sc.control.rise_speed_m_s == 0.1
    assert sc.failsafe.gcs_lost_timeout_s == 8.0
    cfg = from_scenario(sc, 1, b"k" * 32)
    assert cfg.params is sc.search and cfg.control is sc.control and cfg.failsafe is sc.failsafe
    assert Failsafes.standard(timeouts=cfg.failsafe).rules["gcs_lost"].timeout_s == 8.0


def test_toml_syntax_error_reports_its_line():
    text = PAPER.replace("lock = 50.0", "lock = = 50.0")
    lineno = text.splitlines().index("lock = = 50.0") + 1
    with pytest.raises(ScenarioError) as info:
        parse_scenario(text, "case.toml")
    assert f"line {lineno}" in str(info.value)
    assert "TOML syntax error" in str(info.value)


@pytest.mark.security
def test_toml_nested_5000_deep_is_one_line_not_a_traceback(tmp_path):
    """Issue 16: tomllib recurses per level, and the loader let its RecursionError out."""
    deep = tmp_path / "deep.toml"
    deep.write_text("a = " + "[" * 5000 + "]" * 5000 + "\n")
    with pytest.raises(ScenarioError, match="nested too deeply"):
        parse_scenario(deep.read_text(), "deep.toml")
    r = _cli("validate", str(deep))
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "Traceback" not in r.stderr


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "asr_swarm", *args], capture_output=True, text=True, timeout=60
    )


def test_validate_prints_summary():
    r = _cli("validate", str(SCENARIOS / "paper.toml"))
    assert r.returncode == 0, r.stderr
    assert "robots    6" in r.stdout
    assert "targets   2" in r.stdout
    assert "29.41 m" in r.stdout  # i_max / notice
    assert "2.00 m" in r.stdout  # i_max / lock


@pytest.mark.parametrize(
    ("text", "words"),
    [
        (PAPER.replace("id = 2", "id = 1"), "robots[1].id: duplicate robot id 1"),
        (PAPER.replace("lock = 50.0", "lock = = 50.0"), "TOML syntax error"),
        (b"\xff\xfe not text", "not UTF-8"),
    ],
)
def test_validate_bad_file_one_line_exit_2(tmp_path, text, words):
    f = tmp_path / "bad.toml"
    f.write_bytes(text if isinstance(text, bytes) else text.encode())
    r = _cli("validate", str(f))
    assert r.returncode == 2
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert words in lines[0]
    assert "Traceback" not in r.stderr


def test_validate_missing_file(tmp_path):
    r = _cli("validate", str(tmp_path / "nope.toml"))
    assert r.returncode == 2
    assert "cannot read scenario" in r.stderr
    assert "Traceback" not in r.stderr
