"""The onboard agent: one per robot, its loops in one scheduler table.

| task           | rate  | budget | does                                                          |
|----------------|-------|--------|---------------------------------------------------------------|
| fast           | 50 Hz | 5 ms   | sensors -> EKF -> controller -> allocation -> CAN; ESC status |
| modem_rx       | 5 Hz  | 2 ms   | what the modem received, for the brain; lockstep: waits       |
|                |       |        | for the acoustic emulator to deliver through this tick        |
| stage          | 5 Hz  | 20 ms  | the search brain (firmware_py.search), unchanged              |
| modem_tx       | 5 Hz  | 2 ms   | the brain's frames to the modem                               |
| heartbeat      | 1 Hz  | 5 ms   | CAN FcHeartbeat; MAVLink HEARTBEAT                            |
| telemetry      | 10 Hz | 5 ms   | MAVLink: STATUSTEXT out; commands and service requests in;    |
|                |       |        | the telemetry streams that are due (firmware_py.telemetry)    |
| failsafe       | 10 Hz | 2 ms   | the EKF's health; the failsafe rules but ``stall`` (the       |
|                |       |        | watchdog's)                                                   |
| status         | 1 Hz  | 5 ms   | loop figures and counters on the mesh                         |

The modem tasks run on the stage's grid, around it (as ArduSub's update_receive and
update_send): a frame that arrived by a tick reaches the brain on that tick, and the
brain's frames leave on it. The brain decodes each frame once and counts what it refuses.
Frames that arrive while the brain is not running (disarmed, idle, returning, or --goto)
are dropped and counted (``dropped_idle``): a stale bid or share would mislead it later.

MAVLink services (firmware_py.services): the parameters are the ``[search]``, ``[control]``
and ``[failsafe]`` settings (protocol/params.py), applied live and persisted to
``params_file``; the mission is read only; DO_SET_MODE and SET_MODE choose the stages
``CHOOSABLE_STAGES`` names, as MISSION_START and RETURN_TO_LAUNCH do.

The agent starts disarmed with its thrusters disabled. It runs on the sim's clock ticks
(``protocol.clock``), paced ones at its own phase in the tick (``PHASE_SPREAD``); in
lockstep it acknowledges each tick once its tasks are done, with the counts of CAN and
modem frames it has sent.

The ``stall`` failsafe is judged by a watchdog thread outside the loop it watches (as
ArduPilot's scheduler watchdog): when the loop has taken no tick for
``failsafe.stall_timeout_s`` wall seconds it trips the rule, and while it stays tripped it
sends the ESCs disabled set-points itself, since the loop is blocked; the rule clears
once the loop runs again. The watchdog also judges ``sim_lost``: no tick at all, fresh or
repeated, for ``failsafe.sim_lost_timeout_s`` wall seconds (a sim that is gone). Its
action ``surface`` (``--sim-loss``, the default) ends the agent, whose world is gone;
``hold`` waits for the ticks to come back. Wall time, because agent time stops with the
loop and with the ticks. The watchdog sends the STATUSTEXTs of the rules it judges
itself, since the loop that would send them is not running. The loop and the watchdog
share the CAN bus (``_can_lock``: a round of set-points, its rolling counter, the CAN
log), the failsafe table and its counts (``_fs_lock``) and the MAVLink link (its own
lock); texts go through a deque.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import numpy as np

from firmware_py.config import AgentConfig
from firmware_py.control.allocation import JetCommand, allocate, setpoints
from firmware_py.control.controller import Controller
from firmware_py.drivers.mavlink_io import MavlinkIO
from firmware_py.drivers.mesh import Mesh
from firmware_py.estimation.ekf import NavEkf
from firmware_py.estimation.health import EkfHealth
from firmware_py.failsafe import Action, Failsafes
from firmware_py.scheduler import Scheduler, Task
from firmware_py.search import BrainConfig, BrainInput, EventKind, TargetFlag, make_brain
from firmware_py.services import MissionService, ParamService, ftp_handler, timesync_handler
from firmware_py.telemetry import Telemetry
from protocol import mavlink as mp
from protocol import messages as m
from protocol import params as P
from protocol import thrusters
from protocol import topics as T
from protocol.acoustic import Stage, StatusFlag
from protocol.clock import ClockError, TickClock
from protocol.thrusters import (
    CanFrameError,
    EscFault,
    EscHeartbeat,
    EscStatus,
    FcHeartbeat,
    FcState,
)
from protocol.transport.can_bus import log_channel, send_frames
from protocol.transport.mavlink_link import check_sender

log = logging.getLogger("asr.agent")

MODEM_WAIT_S = 1.0  # lockstep: how long modem_rx waits for the acoustic emulator
# Paced (real time or a finite speed-up) the robots' loops are spread by roster order over
# this fraction of each tick, and each slower task over the same fraction of its period,
# as separate computers' loops are out of phase: on one sim host every agent waking on each
# tick at once made the last wait for all the others (a fast loop's p99 lateness of 20 ms
# with 12 robots on two cores). A tick's readings are then taken up to this much later;
# the set-points still reach the next tick.
PHASE_SPREAD = 0.75
MESSAGE_COMMANDS = frozenset({
    mp.mav.MAV_CMD_REQUEST_MESSAGE, mp.mav.MAV_CMD_SET_MESSAGE_INTERVAL,
    mp.mav.MAV_CMD_GET_MESSAGE_INTERVAL, mp.mav.MAV_CMD_GET_HOME_POSITION,
    mp.mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
})  # fmt: skip
WATCHDOG_PERIOD_S = 0.1  # wall seconds between the stall watchdog's looks
CHOOSABLE = ", ".join(s.name for s in sorted(mp.CHOOSABLE_STAGES))  # for a refusal's text
Refusal = mp.Refusal | mp.Refused | None  # what a command handler returns: None accepts


@dataclass
class Health:
    """The last agent time each thing was good (what the failsafe rules take)."""

    imu: float | None = None
    esc: float | None = None
    esc_heartbeat: float | None = None


class Agent:
    def __init__(
        self,
        cfg: AgentConfig,
        session: Any,
        bus: can.BusABC,
        mav: MavlinkIO | None,
        *,
        autostart: bool = False,
        goto: tuple[float, float, float] | None = None,
        can_log: can.Listener | None = None,
        params_file: Path | None = None,
        param_overrides: dict[str, float] | None = None,
    ) -> None:
        self.cfg, self.bus, self.mav = cfg, bus, mav
        # every frame this robot sends and takes, on one channel, stamped clock.unix(t)
        self.can_log = can_log
        self.can_channel = log_channel(bus, cfg.robot_id)
        self.id = cfg.robot_id
        self.mesh = Mesh(session, self.id)
        s = cfg.sensors
        self.ekf = NavEkf(
            cfg.start_position,
            cfg.start_yaw_rad,
            accel_noise_m_s2=max(s.imu.accel_noise_m_s2, 1e-4),
            gyro_noise_rad_s=max(s.imu.gyro_noise_rad_s, 1e-5),
            attitude_noise_rad=max(math.radians(s.imu.attitude_noise_deg), 1e-4),
            depth_noise_m=max(s.depth.noise_m, 1e-3),
            max_speed_m_s=cfg.model.max_speed_m_s,
            sigma_position_m=1.0,  # the launch position is known to about a metre
        )
        self.health = EkfHealth()
        self.controller = Controller(
            cfg.model, cfg.control, water_density_kg_m3=cfg.water_density_kg_m3
        )
        self.brain = make_brain(
            cfg.method,
            BrainConfig(
                robot_id=self.id,
                roster=cfg.roster,
                world_size_m=cfg.world_size_m,
                signal=cfg.signal,
                key=cfg.key,
                speed_m_s=cfg.model.max_speed_m_s,
                robot_radius_m=cfg.model.radius_m,
                params=cfg.params,
                seed=cfg.seed,
                launch_positions_m=cfg.launch_positions_m,
                modem=cfg.modem,
            ),
        )
        self.failsafes = Failsafes.standard(cfg.gcs_loss_action, cfg.failsafe, cfg.sim_loss_action)
        self.clock = TickClock()
        # Paced, this robot's loops run this far into each tick (a fraction of it): see
        # PHASE_SPREAD
        slot = cfg.roster.index(self.id) if self.id in cfg.roster else 0
        self.phase = PHASE_SPREAD * slot / max(len(cfg.roster), 1)
        self.fast_task = Task("fast", 50.0, 0.005, self._fast)
        self.modem_rx_task = Task("modem_rx", 5.0, 0.002, self._modem_rx)
        self.scheduler = Scheduler(
            [
                self.fast_task,
                self.modem_rx_task,
                Task("stage", 5.0, 0.020, self._stage),
                Task("modem_tx", 5.0, 0.002, self._modem_tx),
                Task("heartbeat", 1.0, 0.005, self._heartbeat),
                Task("telemetry", mp.TELEMETRY_FASTEST_HZ, 0.005, self._telemetry),
                Task("failsafe", 10.0, 0.002, self._check_failsafes),
                Task("status", 1.0, 0.005, self._publish_status),
            ]
        )
        self.armed = autostart
        self.searching = autostart and goto is None
        self.returning = False
        self.goto = None if goto is None else np.asarray(goto, dtype=np.float64)
        self.goal = np.asarray(cfg.start_position, dtype=np.float64)
        self.speed = cfg.model.max_speed_m_s
        self.hold_at: np.ndarray | None = None
        self.last = Health()
        self._readings: list[m.Readings] = []  # the ticks' readings the fast loop has not taken
        self.imu: m.Imu | None = None
        self.intensity: float | None = None  # the reading the brain has not used yet
        self.last_intensity: float | None = None  # the last reading: for telemetry
        self.sonar: m.Sonar | None = None
        self.jets: JetCommand | None = None
        self.counter = 0  # the set-points' rolling counter
        # what this process counted (the status also takes the EKF's, the mesh's, the
        # brain's and the MAVLink link's own counts)
        self.can = m.CanCounts()
        self.tripped = m.FailsafeCounts()
        self.cleared = m.FailsafeCounts()
        self.control_invalid = 0
        self.stall_watchdog = 0
        self.modem_received = 0
        self.locks: list[tuple[float, tuple[float, float, float]]] = []  # (t, estimate)
        self.modem_dropped_idle = 0
        self.inbox: list[bytes] = []  # what modem_rx took, for this tick's stage run
        self.outbox: list[bytes] = []  # the brain's frames, for this tick's modem_tx
        self.jet_faults = [EscFault(0)] * thrusters.NUM_THRUSTERS
        self._fc_counter = -1  # the FcHeartbeat's: its first goes out as 0
        self.jet_current_a = [0.0] * thrusters.NUM_THRUSTERS  # the ESCs' last reports
        self.bus_voltage_v: float | None = None  # from the ESC heartbeat: SYS_STATUS's battery
        self.new_fixes: deque[m.Fix] = deque(maxlen=8)  # USBL fixes not yet sent as GPS_RAW_INT
        self.timeouts = cfg.failsafe  # as the parameters have them now
        self._texts: deque[mp.StatusText] = deque()  # both threads append, telemetry sends
        self._n_events = 0
        self._can_lock = threading.Lock()
        self._fs_lock = threading.Lock()
        # wall time the loop last took a tick, fresh or a lockstep repeat (a sim that waits
        # for another agent repeats its tick every 0.2 s, so waiting is not stalling);
        # None until the first: the stall rule does not apply before the loop has run. In
        # lockstep also None once a tick is done: the world waits for the agent, so only a
        # loop stuck inside a tick is a stall, not a sim that is slow to send the next one
        # (a loaded machine starved a sim for 2 s, and every agent stopped its jets)
        self._loop_wall: float | None = None
        self._tick_wall: float | None = None  # wall time of the last tick taken, or None
        self.sim_gone = False  # ended by sim_lost with its action SURFACE
        self._stop = threading.Event()
        self._watchdog = threading.Thread(target=self._watch, name="stall-watchdog", daemon=True)
        self.telemetry: Telemetry | None = None
        self.params: ParamService | None = None
        self._services: dict[str, Any] = {}
        if mav is not None:
            self.telemetry = Telemetry(self, mav)
            settings = P.Settings(self.brain.cfg.params, cfg.control, cfg.failsafe)
            self.params = ParamService(mav, settings, self._retune, params_file, param_overrides)
            mission = MissionService(mav, [] if goto is None else [goto], cfg.origin_deg)
            self._services = {**self.params.handlers, **mission.handlers,
                              "TIMESYNC": timesync_handler(mav, lambda: self.clock.t),
                              "FILE_TRANSFER_PROTOCOL": ftp_handler(mav),
                              "SET_MODE": self._on_set_mode}  # fmt: skip

    # ------------------------------------------------------------------ the loop
    def run(self, stop: threading.Event, duration_s: float = math.inf) -> None:
        """Follow the sim's clock until ``stop`` is set or ``duration_s`` of sim time passed."""
        self._watchdog.start()
        started = False
        try:
            while not stop.is_set() and not self.sim_gone:
                try:
                    arrived, readings = self.mesh.ticks.get(timeout=0.1)
                except queue.Empty:  # no tick yet: look at ``stop`` again
                    continue
                try:
                    fresh = self.clock.on_tick(readings.clock, arrived)
                except ClockError:  # not the sim's: it neither runs the loop nor shows it live
                    self.mesh.rejected[T.SENSORS.name] += 1
                    continue
                self._loop_wall = self._tick_wall = time.monotonic()
                if not fresh:
                    if self.clock.lockstep and readings.clock.tick == self.clock.tick:
                        self._ack()  # a repeat: re-ack
                        self._loop_wall = None
                    continue
                self._readings.append(readings)  # for the fast loop (a repeat carries the same)
                offset = self._phase_offset()
                if offset:
                    stop.wait(max(arrived + offset / self.clock.speedup - time.monotonic(), 0.0))
                now = self.clock.now(time.monotonic())
                if not started:  # the task grid sits on the ticks, at this robot's phase
                    phase = self.phase if offset else 0.0
                    self.scheduler.start(self.clock.t + offset, phase, self.clock.dt)
                    self.brain.keys.epoch = self.clock.epoch  # the frames bind to the mission
                    started = True
                self.scheduler.run_due(now)
                if self.clock.lockstep:
                    self._ack()
                    self._loop_wall = None
                if now >= duration_s:
                    break
        finally:
            self._stop.set()
            self._watchdog.join()  # from here the loop's thread is the only one
            self._disable_thrusters()
            self._publish_status(self.clock.t)  # the final counters, for the report

    def close(self) -> None:
        self._stop.set()
        self.mesh.close()

    def _ack(self) -> None:
        """Lockstep: this tick is done. It names the tick at which modem_rx next runs (the
        first whose time reaches the task's due time, a thousandth of a tick given to float
        error): the emulator marks its deliveries for this robot only from then on."""
        ahead = (self.modem_rx_task.next_due - self.clock.t) / self.clock.dt
        read_tick = self.clock.tick + max(math.ceil(ahead - 1e-3), 0)
        self.mesh.ack(self.clock.tick, self.can.sent, read_tick)

    def _phase_offset(self) -> float:
        """Sim seconds into a tick this robot's loops run: its phase when paced, none in
        lockstep (where the sim waits) or unpaced."""
        if self.clock.lockstep or not math.isfinite(self.clock.speedup):
            return 0.0
        return self.phase * self.clock.dt

    # ------------------------------------------------------------------ fast loop
    def _fast(self, t: float) -> None:
        self._sensors_in()
        self._can_in(t)
        force, torque = self._control(t)
        self.jets = allocate(
            force,
            torque,
            thrust_max=self.cfg.model.thrust_max_n,
            yaw_limit_rad=math.radians(self.cfg.model.nozzle_yaw_limit_deg),
            previous=self.jets,
        )
        self._send_setpoints(self.jets, self.armed and self.failsafes.action is not Action.STOP)

    def _sensors_in(self) -> None:
        """The readings of the ticks since the last run, in the order the sim made them."""
        for r in self._readings:
            if r.imu is not None:
                self.imu = r.imu
                self.last.imu = r.imu.t
                self.ekf.predict(r.imu)
            if r.depth is not None:
                self.ekf.update_depth(r.depth)
            if r.intensity is not None:
                self.intensity = self.last_intensity = r.intensity.value
            if r.sonar is not None:
                self.sonar = r.sonar
            for fix in r.fixes:
                self.ekf.update_fix(fix)
                self.new_fixes.append(fix)  # for GPS_RAW_INT
        self._readings.clear()

    def _can_in(self, t: float) -> None:
        while (frame := self.bus.recv(timeout=0.0)) is not None:
            if self.can_log is not None:
                frame.timestamp, frame.channel = self.clock.unix(t), self.can_channel
                with self._can_lock:  # the watchdog may be logging what it sends
                    self.can_log(frame)
            try:
                rec = thrusters.decode(frame)
            except CanFrameError as exc:
                bad = self.can.bad
                bad[exc.reason] = bad.get(exc.reason, 0) + 1
                continue
            if isinstance(rec, EscStatus):
                self.can.esc_status += 1
                if rec.fault:
                    self.can.esc_fault_reports += 1
                self.jet_faults[rec.thruster] = rec.fault
                self.jet_current_a[rec.thruster] = rec.current_a
            elif isinstance(rec, EscHeartbeat):
                self.bus_voltage_v = rec.bus_voltage_v
                self.can.esc_heartbeat += 1
                self.last.esc_heartbeat = t
        heartbeat_ok = (
            self.last.esc_heartbeat is not None
            and t - self.last.esc_heartbeat < self.timeouts.esc_heartbeat_timeout_s
        )
        if heartbeat_ok and not self.esc_faults:
            self.last.esc = t

    @property
    def esc_faults(self) -> EscFault:
        """Every fault bit any jet reports (a command timeout while armed means our
        set-points are not reaching the ESC)."""
        out = EscFault(0)
        for f in self.jet_faults:
            out |= f
        return out

    def _fc_heartbeat(self) -> None:
        """The DBC's FcHeartbeat (0x131, 1 Hz): the ESC and a bus tool see the agent alive."""
        if self.failsafes.active:
            state = FcState.FAILSAFE
        else:
            state = FcState.ARMED if self.armed else FcState.STANDBY
        with self._can_lock:
            self._fc_counter = (self._fc_counter + 1) % 256
            self._send_frames([thrusters.encode(FcHeartbeat(self._fc_counter, state))])

    def _send_frames(self, frames: list[can.Message]) -> None:
        """Frames on the bus at once, counted and logged; the caller holds ``_can_lock``."""
        try:
            send_frames(self.bus, frames)
        except can.CanError:
            self.can.send_errors += len(frames)
            return
        self.can.sent += len(frames)
        if self.can_log is not None:
            stamp = self.clock.unix(self.clock.t)
            for frame in frames:
                frame.timestamp, frame.is_rx, frame.channel = stamp, False, self.can_channel
                self.can_log(frame)

    def _send_setpoints(self, jets: JetCommand, enable: bool) -> None:
        """One round of set-points, a frame per jet. The loop and the stall watchdog both
        send: a round, its rolling counter, the sent count and the log go under one lock."""
        with self._can_lock:
            self.counter = (self.counter + 1) % 16
            self._send_frames(
                [thrusters.encode(sp) for sp in setpoints(jets, self.counter, enable)]
            )

    def _control(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        action = self.failsafes.action
        if action is Action.STOP or not self.armed:
            self.controller.stop()
        elif action is Action.SURFACE or self.returning:
            self.controller.return_to_surface()
        elif self.controller.mode != "track":
            self.controller.reset()
        goal = self.goal
        if action is Action.HOLD:
            if self.hold_at is None:
                self.hold_at = self.ekf.position.copy()
            goal = self.hold_at
        else:
            self.hold_at = None
        imu = self.imu
        roll, pitch = (imu.attitude_rad[0], imu.attitude_rad[1]) if imu else (0.0, 0.0)
        gyro = imu.gyro_rad_s if imu else (0.0, 0.0, 0.0)
        try:
            return self.controller.update(
                self.fast_task.period,
                goal,
                self.speed,
                self.ekf.position,
                self.ekf.velocity,
                (roll, pitch, self.ekf.yaw),
                gyro,
            )
        except ValueError:
            self.control_invalid += 1
            return np.zeros(3), np.zeros(3)

    # ------------------------------------------------------------------ stage loop
    @property
    def brain_runs(self) -> bool:
        """The stage task steps the brain (and so takes frames) only while searching."""
        return self.goto is None and self.searching and self.armed and not self.returning

    def _modem_rx(self, t: float) -> None:
        """Take what the modem received, for this tick's stage run."""
        runs = self.brain_runs
        if runs and self.clock.lockstep and self.mesh.rx_through >= 0:
            # the acoustic emulator marks each tick it has delivered: wait for this one, so
            # that what the brain hears on a tick is the same on every run
            deadline = time.monotonic() + MODEM_WAIT_S
            while self.mesh.rx_through < t - 1e-9 and time.monotonic() < deadline:
                time.sleep(0.0005)
        frames = self.mesh.take_rx()
        self.modem_received += len(frames)
        if runs:
            self.inbox.extend(frames)  # the brain decodes and checks them, once
        else:
            self.modem_dropped_idle += len(frames)

    def _stage(self, t: float) -> None:
        if self.goto is not None:
            self.goal = self.goto
            return
        if not self.brain_runs:
            return
        sonar = self.sonar
        self.brain.status_flags = self._status_flags()
        out = self.brain.step(
            BrainInput(
                t=t,
                position=self.ekf.position.copy(),
                yaw_rad=self.ekf.yaw,
                intensity=self.intensity,
                sonar=sonar.ranges_m if sonar else None,
                sonar_max_m=sonar.max_range_m if sonar else 10.0,
                frames=tuple(self.inbox),
            )
        )
        self.intensity = None  # a reading is used once
        self.sonar = None
        self.goal = np.asarray(out.goal, dtype=np.float64)
        self.speed = min(self.speed, out.speed_m_s)
        self.inbox.clear()
        self.outbox.extend(out.frames)
        self._report_events()

    def _modem_tx(self, t: float) -> None:
        """Hand the brain's frames of this tick to the modem."""
        for frame in self.outbox:
            self.mesh.send_frame(t, frame)
        self.outbox.clear()

    def _report_events(self) -> None:
        for ev in self.brain.events[self._n_events :]:
            d = ev.data
            if ev.kind is EventKind.NOTICE:
                self._texts.append(mp.noticed_text(d["intensity"]))
            elif ev.kind in (EventKind.AWARD, EventKind.JOIN):
                self._texts.append(mp.alliance_text(d["members"]))
            elif ev.kind is EventKind.LOCK:
                self._texts.append(mp.locked_text(d["position"]))
                self.locks.append((ev.t, tuple(d["position"])))
        self._n_events = len(self.brain.events)

    @property
    def stage(self) -> Stage:
        if self.failsafes.active:
            return Stage.FAILSAFE
        if self.returning:
            return Stage.RETURN
        if not self.searching:
            return Stage.IDLE
        return self.brain.stage

    def _status_flags(self) -> StatusFlag:
        flags = StatusFlag(0)
        if self.armed:
            flags |= StatusFlag.ARMED
        if self.health.reason is None:
            flags |= StatusFlag.EKF_OK
        if self.failsafes.active:
            flags |= StatusFlag.FAILSAFE
        return flags

    # ------------------------------------------------------------------ failsafes
    def _check_failsafes(self, t: float) -> None:
        """Every rule but ``stall`` (the watchdog's), on agent time. The EKF's health is
        judged here, at the rules' rate: run every control tick, its Cholesky test cost as
        much as an EKF prediction, and only the rules and the status read it."""
        self.health.update(t, self.ekf)
        heard = self.mav.last_gcs_heartbeat if self.mav else None
        # the ground station lives in real time: its wall-clock silence, as an agent-time
        # "last ok"
        gcs = None if heard is None else t - (time.monotonic() - heard)
        self._judge(
            t,
            {
                "gcs_lost": gcs,
                "ekf": self.health.last_healthy_t,
                "esc": self.last.esc if self.armed else t,
                "sensor": self.last.imu,
            },
        )

    def _judge(self, t: float, last_ok: dict[str, float | None]) -> bool:
        """Feed rules (from either thread); count, report and log what changed; True if
        anything did."""
        with self._fs_lock:
            changes = self.failsafes.update(t, last_ok)
            for name, change in changes:
                tripped = change == "tripped"
                counts = self.tripped if tripped else self.cleared
                setattr(counts, name, getattr(counts, name) + 1)
                text = mp.failsafe_text if tripped else mp.failsafe_cleared_text
                self._texts.append(text(name))
                log.warning(
                    "robot %d failsafe %s %s at t=%.2f", self.id, name, change, self.clock.t
                )
        return bool(changes)

    def _watch(self) -> None:
        """The stall and sim_lost rules, judged on the wall clock from outside the loop."""
        rules = self.failsafes.rules
        while not self._stop.wait(WATCHDOG_PERIOD_S):
            if self._judge(time.monotonic(), {"stall": self._loop_wall,
                                              "sim_lost": self._tick_wall}):  # fmt: skip
                self._send_texts()  # the loop that sends them is not running
            if rules["stall"].tripped:
                self.stall_watchdog += 1  # the loop is blocked: nobody else tells the ESCs
                self._disable_thrusters()
            lost = rules["sim_lost"]
            if lost.tripped and lost.action is Action.SURFACE and not self.sim_gone:
                log.error("robot %d: no tick from the sim for %g s: stopping", self.id,
                          lost.timeout_s)  # fmt: skip
                self.sim_gone = True

    def _disable_thrusters(self) -> None:
        cmd = allocate(
            np.zeros(3),
            np.zeros(3),
            thrust_max=self.cfg.model.thrust_max_n,
            yaw_limit_rad=math.radians(self.cfg.model.nozzle_yaw_limit_deg),
            previous=self.jets,
        )
        self._send_setpoints(cmd, False)

    # ------------------------------------------------------------------ telemetry
    def _heartbeat(self, t: float) -> None:
        self._fc_heartbeat()
        if self.mav is not None:
            self.mav.heartbeat(self.stage, self.armed)

    def _telemetry(self, t: float) -> None:
        self._send_texts()
        if self.mav is not None and self.telemetry is not None:
            self.mav.poll(self._on_command, self._services)
            self.telemetry.run(t)

    def _send_texts(self) -> None:
        while self._texts:  # drained without a link too: nobody else would
            text = self._texts.popleft()
            if self.mav is not None:
                self.mav.text(text)

    def locked_count(self) -> int:
        return sum(1 for i in self.brain.targets.values() if i.flag is TargetFlag.SEARCHED)

    def _on_command(self, msg: Any) -> Refusal:
        cmd, mav = msg.command, mp.mav
        if cmd == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.param1 not in (0.0, 1.0):
                return mp.Refused(mp.Refusal.BAD_PARAM, "1 arm, 0 disarm")
            self.armed = msg.param1 == 1.0
            if not self.armed:
                self.searching = False
            log.info("robot %d %s", self.id, "armed" if self.armed else "disarmed")
        elif cmd == mav.MAV_CMD_MISSION_START:
            return self._choose(Stage.CRUISE)
        elif cmd == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self._choose(Stage.RETURN)
        elif cmd == mav.MAV_CMD_DO_SET_MODE:
            return self._set_mode(msg.param1, msg.param2)
        elif cmd == mav.MAV_CMD_DO_CHANGE_SPEED:
            v = msg.param2
            if v == -2:
                self.speed = self.cfg.model.max_speed_m_s
            elif v != -1:
                if not 0 < v <= self.cfg.model.max_speed_m_s:
                    top = self.cfg.model.max_speed_m_s
                    return mp.Refused(mp.Refusal.BAD_PARAM, f"0 < m/s <= {top:g}")
                self.speed = float(v)
        elif cmd in MESSAGE_COMMANDS:
            return self._message_command(cmd, msg)
        else:
            return mp.Refusal.UNSUPPORTED
        return None

    def _message_command(self, cmd: int, msg: Any) -> Refusal:
        """The commands about messages: request one, change or tell a stream's rate."""
        assert self.telemetry is not None
        mav, tm = mp.mav, self.telemetry
        if cmd == mav.MAV_CMD_GET_HOME_POSITION:
            name: str | None = "HOME_POSITION"
        elif cmd == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            name = "AUTOPILOT_VERSION"
        elif (msg_id := _whole(msg.param1)) is not None:
            name = mp.message_name(msg_id)
        else:
            return mp.Refused(mp.Refusal.BAD_PARAM, "a message id")
        if cmd == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            try:
                tm.streams.set(name or "", msg.param2)
            except ValueError:
                shortest = round(tm.streams.shortest_s * 1e6)
                return mp.Refused(mp.Refusal.BAD_PARAM, f"a stream, >= {shortest} us")
        elif cmd == mav.MAV_CMD_GET_MESSAGE_INTERVAL:
            if name is None:
                return mp.Refused(mp.Refusal.BAD_PARAM, "a message id")
            tm.requested.append(("MESSAGE_INTERVAL", name))
        elif name in mp.REQUESTABLE:
            tm.requested.append((name, name))
        else:
            return mp.Refusal.UNSUPPORTED
        return None

    def _set_mode(self, base_mode: float, custom_mode: float) -> Refusal:
        """DO_SET_MODE and SET_MODE: the stage a user chose (``CHOOSABLE_STAGES``)."""
        base = _whole(base_mode)
        if base is None or not base & mp.mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return mp.Refused(mp.Refusal.BAD_PARAM, "custom mode flag")
        try:
            stage = Stage(_whole(custom_mode))
        except ValueError:
            return mp.Refused(mp.Refusal.BAD_PARAM, CHOOSABLE)
        return self._choose(stage)

    def _choose(self, stage: Stage) -> Refusal:
        if stage not in mp.CHOOSABLE_STAGES:
            return mp.Refused(mp.Refusal.BAD_PARAM, CHOOSABLE)
        if stage is Stage.CRUISE:
            if not self.armed:
                return mp.Refusal.NOT_NOW
            self.searching, self.returning = True, False
        elif stage is Stage.RETURN:
            self.returning, self.searching = True, False
        else:  # IDLE: stop searching, hold where it is
            self.searching = self.returning = False
            self.goal = self.ekf.position.copy()
        self._texts.append(mp.stage_text(stage))
        return None

    def _on_set_mode(self, frame: Any) -> None:
        """The SET_MODE message (deprecated, still what some GCSs send): as DO_SET_MODE,
        acknowledged as ArduPilot does, with COMMAND_ACK for message id 11."""
        assert self.mav is not None
        msg = frame.msg
        refusal = check_sender(frame) or self._set_mode(msg.base_mode, msg.custom_mode)
        self.mav.answer(msg, mp.mav.MAVLINK_MSG_ID_SET_MODE, refusal)

    def _retune(self, settings: P.Settings) -> None:
        """Parameters set from the ground station, live: brain, controller, failsafes."""
        self.brain.retune(settings.search)
        self.controller.retune(settings.control)
        with self._fs_lock:  # the watchdog reads the stall and sim_lost timeouts
            self.failsafes.retime(settings.failsafe)
            self.timeouts = settings.failsafe

    # ------------------------------------------------------------------ status
    def position_sd(self) -> float:
        return float(np.sqrt(np.sum(self.ekf.position_sd**2)))

    def counters(self) -> m.AgentCounters:
        """Everything this robot counted, as its status carries it."""
        bc = self.brain.counters
        return m.AgentCounters(
            can=self.can,
            mavlink=self.mav.counts() if self.mav else m.MavlinkCounts(),
            modem=m.ModemCounts(
                sent=self.mesh.modem_frames,
                received=self.modem_received,
                dropped_idle=self.modem_dropped_idle,
                frames_in=bc.frames_in,
                frames_out=bc.frames_out,
                duplicates=bc.duplicates,
                rejects=dict(bc.rejects),
            ),
            mesh_rejected=dict(self.mesh.rejected),
            ekf=m.EkfCounts(dict(self.ekf.rejected), self.ekf.late_dropped),
            failsafe_tripped=self.tripped,
            failsafe_cleared=self.cleared,
            control_invalid=self.control_invalid,
            stall_watchdog=self.stall_watchdog,
        )

    def _publish_status(self, t: float) -> None:
        est = tuple(float(v) for v in self.ekf.position)
        figures, sd = self.scheduler.figures(), self.position_sd()
        status = m.AgentStatus(
            t, self.id, int(self.stage), figures, self.counters(), est, sd, tuple(self.locks)
        )
        self.mesh.publish_status(status)


def _whole(v: float) -> int | None:
    """A command parameter that must be a whole number, or None if it is not one (NaN and
    infinities included: a frame must not be able to raise)."""
    return int(v) if math.isfinite(v) and v == int(v) else None
