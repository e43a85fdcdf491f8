"""The mission report from typed agent status: the fields land under the report.json keys
of DESIGN.md §7, a restarted robot's earlier processes are summed in field by field, and
the status survives the wire, a newer reader taking an older writer's shorter status."""

from __future__ import annotations

import msgspec
from helpers import ONE_ROBOT

from protocol import messages as m
from protocol import topics as T
from protocol.mission_key import default_key
from protocol.scenario import parse_scenario
from sim_bridge.mission.report import RobotFacts, RunFacts, report
from sim_bridge.mission.watch import Watch


def counters(k: int) -> m.AgentCounters:
    """Counts that are ``k`` times a pattern, so two of them sum to a known one."""
    return m.AgentCounters(
        can=m.CanCounts(400 * k, k, 30 * k, 10 * k, 2 * k, {"dlc": k}),
        mavlink=m.MavlinkCounts(90 * k, {"signed": 5 * k, "unsigned": k}, {"accepted": k}),
        modem=m.ModemCounts(7 * k, 12 * k, k, 11 * k, 6 * k, k, {"auth": 3 * k}),
        mesh_rejected={"imu": 4 * k},
        ekf=m.EkfCounts({"depth": 2 * k}, k),
        failsafe_tripped=m.FailsafeCounts(gcs_lost=k, esc=2 * k),
        failsafe_cleared=m.FailsafeCounts(gcs_lost=k),
        control_invalid=k,
        stall_watchdog=3 * k,
    )


def one_robot_report(status: m.AgentCounters, earlier: m.AgentCounters | None = None) -> dict:
    w = Watch(parse_scenario(ONE_ROBOT, "one.toml"), default_key())
    w.on_status(m.AgentStatus(10.0, 1, 1, {}, status))
    w.on_sim(m.SimStats(10.0, 500, 1.0, {"1": {"can_received": 390, "esc_bad_crc": 2}}, 0, []))
    facts = RobotFacts([0], [])
    if earlier is not None:
        facts.earlier = earlier
    return report(w, RunFacts(20.0, "lockstep", "iabc", {}, {1: facts}, [], None))["robots"]["1"]


def test_the_typed_status_lands_under_the_report_keys():
    r = one_robot_report(counters(1))
    assert r["can"] == {
        "sent_by_agent": 400,
        "taken_by_esc": 390,
        "esc_timeouts": 0,
        "esc_fault_reports": 2,
        "send_errors": 1,
        "drops": {"fault": 0, "esc_bad_crc": 2, "agent_bad_dlc": 1},
    }
    assert r["mavlink"]["sent_by_agent"] == 90
    assert r["mavlink"]["agent_received"] == {"signed": 5, "unsigned": 1}
    assert r["mavlink"]["commands"] == {"accepted": 1}
    assert r["mesh"] == {"rejected": {"imu": 4}, "modem_rejected": {"auth": 3}}
    assert r["failsafes"] == {"gcs_lost": 1, "ekf": 0, "esc": 2, "sensor": 0, "stall": 0,
                              "sim_lost": 0}  # fmt: skip
    c = r["counters"]
    assert list(c) == sorted(c)
    expected = {
        "can_frames_sent": 400,
        "can_send_errors": 1,
        "esc_status": 30,
        "esc_heartbeat": 10,
        "esc_fault_reports": 2,
        "can_bad_dlc": 1,
        "mavlink_sent": 90,
        "mavlink_rx_signed": 5,
        "mavlink_rx_unsigned": 1,
        "mavlink_command_accepted": 1,
        "modem_frames_sent": 7,
        "modem_rejected_auth": 3,
        "mesh_rejected_imu": 4,
        "ekf_rejected_depth": 2,
        "ekf_late_dropped": 1,
        "failsafe_gcs_lost_tripped": 1,
        "failsafe_gcs_lost_cleared": 1,
        "failsafe_esc_tripped": 2,
        "control_invalid": 1,
        "stall_watchdog": 3,
    }
    assert {k: c[k] for k in expected} == expected
    # added: the brain's view of the modem, and every rule's trips and clears, 0 included
    assert (c["modem_frames_received"], c["modem_frames_in"], c["modem_duplicates"]) == (12, 11, 1)
    assert c["failsafe_stall_tripped"] == 0 and c["failsafe_ekf_cleared"] == 0


def test_a_restarted_robot_sums_its_processes_field_by_field():
    assert m.summed(counters(1), counters(2)) == counters(3)
    one = m.AgentCounters(can=m.CanCounts(bad={"dlc": 1}))
    two = m.AgentCounters(can=m.CanCounts(bad={"crc": 2}))
    assert m.summed(one, two).can.bad == {"crc": 2, "dlc": 1}  # keys of either
    r = one_robot_report(counters(2), earlier=counters(1))
    assert r["can"]["sent_by_agent"] == 1200 and r["failsafes"]["esc"] == 6
    assert r["counters"]["modem_rejected_auth"] == 9


def test_a_robot_never_heard_reports_zeros():
    w = Watch(parse_scenario(ONE_ROBOT, "one.toml"), default_key())
    rep = report(w, RunFacts(1.0, "lockstep", "iabc", {}, {1: RobotFacts()}, [], None))["robots"][
        "1"
    ]
    assert rep["failsafes"] == dict.fromkeys(m.FailsafeCounts.__struct_fields__, 0)
    assert rep["can"]["sent_by_agent"] == 0 and rep["final_stage"] is None


def test_the_status_round_trips_and_an_older_shorter_one_reads_as_zeros():
    status = m.AgentStatus(3.0, 1, 2, {}, counters(1), (1.0, 2.0, 3.0), 0.5)
    assert T.AGENT_STATUS.decode(T.AGENT_STATUS.encode(status)) == status

    class OlderCan(msgspec.Struct, array_like=True):  # before esc_status and the rest
        sent: int
        send_errors: int

    older = msgspec.msgpack.encode(OlderCan(5, 1))
    assert msgspec.msgpack.decode(older, type=m.CanCounts) == m.CanCounts(sent=5, send_errors=1)
