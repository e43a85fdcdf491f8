"""The onboard agent: one per robot, its loops in one scheduler table.

| task      | rate   | budget | does                                                        |
|-----------|--------|--------|-------------------------------------------------------------|
| fast      | 50 Hz  | 5 ms   | sensors -> EKF -> controller -> allocation -> CAN; ESC status |
| stage     | 5 Hz   | 20 ms  | the search brain (firmware_py.search), unchanged            |
| modem     | 10 Hz  | 2 ms   | frames to and from the acoustic emulator, checked and counted |
| telemetry | 10 Hz  | 5 ms   | MAVLink out, commands in                                    |
| failsafe  | 10 Hz  | 2 ms   | the failsafe rules                                          |
| status    | 1 Hz   | 5 ms   | loop figures and counters on the mesh                       |

The agent starts disarmed with its thrusters disabled. It runs on the sim's clock ticks
(``protocol.clock``); in lockstep it acknowledges each tick once its tasks are done,
with the counts of CAN and modem frames it has sent. A watchdog thread disables the
thrusters if the fast loop stops for 2 s.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections import Counter
from dataclasses import dataclass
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
from protocol import mavlink as mp
from protocol import messages as m
from protocol import thrusters
from protocol.acoustic import FrameError, Stage, StatusFlag, decode
from protocol.clock import TickClock
from protocol.thrusters import CanFrameError, EscFault, EscHeartbeat, EscStatus

log = logging.getLogger("asr.agent")

MODEM_WAIT_S = 1.0  # lockstep: how long the stage loop waits for the acoustic emulator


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
    ) -> None:
        self.cfg, self.bus, self.mav = cfg, bus, mav
        self.can_log = can_log  # every frame this robot sends and takes, stamped in agent time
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
            ),
        )
        self.failsafes = Failsafes.standard(cfg.gcs_loss_action, cfg.failsafe)
        self.clock = TickClock()
        self.scheduler = Scheduler(
            [
                Task("fast", 50.0, 0.005, self._fast),
                Task("stage", 5.0, 0.020, self._stage),
                Task("modem", 10.0, 0.002, self._modem),
                Task("telemetry", 10.0, 0.005, self._telemetry),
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
        self.imu: m.Imu | None = None
        self.intensity: float | None = None
        self.sonar: m.Sonar | None = None
        self.jets: JetCommand | None = None
        self.counter = 0
        self.can_frames = 0
        self.counters: Counter[str] = Counter()
        self.modem_rejects: Counter[str] = Counter()
        self.inbox: list[bytes] = []  # received frames that decode, for the next stage run
        self.outbox: list[bytes] = []  # the brain's frames, for the next modem run
        self.jet_faults = [EscFault(0)] * thrusters.NUM_THRUSTERS
        self._texts: list[mp.StatusText] = []
        self._n_events = 0
        self._telemetry_n = 0
        # wall time the loop last took a tick, fresh or a lockstep repeat: a sim that waits
        # for another agent repeats its tick every 0.2 s, so waiting is not stalling
        self._loop_wall = time.monotonic()
        self._last_fast_t: float | None = None
        self._stop = threading.Event()
        self._watchdog = threading.Thread(target=self._watch, name="stall-watchdog", daemon=True)

    # ------------------------------------------------------------------ the loop
    def run(self, stop: threading.Event, duration_s: float = math.inf) -> None:
        """Follow the sim's clock until ``stop`` is set or ``duration_s`` of sim time passed."""
        self._watchdog.start()
        started = False
        try:
            while not stop.is_set():
                try:
                    arrived, tick = self.mesh.ticks.get(timeout=0.1)
                except queue.Empty:  # no tick yet: look at ``stop`` again
                    continue
                self._loop_wall = time.monotonic()
                if not self.clock.on_tick(tick, arrived):
                    if self.clock.lockstep and tick.tick == self.clock.tick:
                        self.mesh.ack(self.clock.tick, self.can_frames)  # a repeat: re-ack
                    continue
                now = self.clock.now(time.monotonic())
                if not started:
                    self.scheduler.start(self.clock.t)  # the task grid sits on the ticks
                    started = True
                self.scheduler.run_due(now)
                if self.clock.lockstep:
                    self.mesh.ack(self.clock.tick, self.can_frames)
                if now >= duration_s:
                    break
        finally:
            self._stop.set()
            self._disable_thrusters()
            self._publish_status(self.clock.t)  # the final counters, for the report

    def close(self) -> None:
        self._stop.set()
        self.mesh.close()

    # ------------------------------------------------------------------ fast loop
    def _fast(self, t: float) -> None:
        self._last_fast_t = t
        self._sensors_in()
        self._can_in(t)
        self.health.update(t, self.ekf)
        force, torque = self._control(t)
        self.jets = allocate(
            force,
            torque,
            thrust_max=self.cfg.model.thrust_max_n,
            yaw_limit_rad=math.radians(self.cfg.model.nozzle_yaw_limit_deg),
            previous=self.jets,
        )
        enable = self.armed and self.failsafes.action is not Action.STOP
        self.counter = (self.counter + 1) % 16
        for sp in setpoints(self.jets, self.counter, enable):
            self._send_can(thrusters.encode(sp))

    def _sensors_in(self) -> None:
        q = self.mesh.sensors
        while q:
            msg = q.popleft()
            if isinstance(msg, m.Imu):
                self.imu = msg
                self.last.imu = msg.t
                self.ekf.predict(msg)
            elif isinstance(msg, m.Depth):
                self.ekf.update_depth(msg)
            elif isinstance(msg, m.Fix):
                self.ekf.update_fix(msg)
            elif isinstance(msg, m.Intensity):
                self.intensity = msg.value
            elif isinstance(msg, m.Sonar):
                self.sonar = msg

    def _can_in(self, t: float) -> None:
        while (frame := self.bus.recv(timeout=0.0)) is not None:
            if self.can_log is not None:
                frame.timestamp = t
                self.can_log(frame)
            try:
                rec = thrusters.decode(frame)
            except CanFrameError as exc:
                self.counters[f"can_bad_{exc.reason}"] += 1
                continue
            if isinstance(rec, EscStatus):
                self.counters["esc_status"] += 1
                if rec.fault:
                    self.counters["esc_fault_reports"] += 1
                self.jet_faults[rec.thruster] = rec.fault
            elif isinstance(rec, EscHeartbeat):
                self.counters["esc_heartbeat"] += 1
                self.last.esc_heartbeat = t
        heartbeat_ok = (
            self.last.esc_heartbeat is not None
            and t - self.last.esc_heartbeat < self.cfg.failsafe.esc_heartbeat_timeout_s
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

    def _send_can(self, frame: can.Message) -> None:
        try:
            self.bus.send(frame)
            self.can_frames += 1
        except can.CanError:
            self.counters["can_send_errors"] += 1
            return
        if self.can_log is not None:
            frame.timestamp, frame.is_rx = self.clock.t, False
            self.can_log(frame)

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
                0.02,
                goal,
                self.speed,
                self.ekf.position,
                self.ekf.velocity,
                (roll, pitch, self.ekf.yaw),
                gyro,
            )
        except ValueError:
            self.counters["control_invalid"] += 1
            return np.zeros(3), np.zeros(3)

    # ------------------------------------------------------------------ stage loop
    def _stage(self, t: float) -> None:
        if self.goto is not None:
            self.goal = self.goto
            return
        if not (self.searching and self.armed) or self.returning:
            return
        if self.clock.lockstep and self.mesh.rx_through >= 0:
            # the acoustic emulator marks each tick it has delivered; wait for this one
            deadline = time.monotonic() + MODEM_WAIT_S
            while self.mesh.rx_through < t - 1e-9 and time.monotonic() < deadline:
                time.sleep(0.0005)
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

    # ------------------------------------------------------------------ modem
    def _modem(self, t: float) -> None:
        """Hand the brain's frames to the modem; take what it received, keeping only
        frames that decode with the mission key (rejects counted by reason)."""
        for frame in self.outbox:
            self.mesh.send_frame(t, frame)
        self.outbox.clear()
        for frame in self.mesh.take_rx():
            try:
                decode(frame, self.cfg.key)
            except FrameError as exc:
                self.modem_rejects[str(exc.reason)] += 1
                continue
            self.inbox.append(frame)

    def _report_events(self) -> None:
        for ev in self.brain.events[self._n_events :]:
            d = ev.data
            if ev.kind is EventKind.NOTICE:
                self._texts.append(mp.noticed_text(d["intensity"]))
            elif ev.kind in (EventKind.AWARD, EventKind.JOIN):
                self._texts.append(mp.alliance_text(d["members"]))
            elif ev.kind is EventKind.LOCK:
                self._texts.append(mp.locked_text(d["position"]))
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
        heard = self.mav.last_gcs_heartbeat if self.mav else None
        # the rules run on agent time: the wall-clock silence, as an agent-time "last ok"
        gcs = None if heard is None else t - (time.monotonic() - heard)
        for name, change in self.failsafes.update(
            t,
            {
                "gcs_lost": gcs,
                "ekf": self.health.last_healthy_t,
                "esc": self.last.esc if self.armed else t,
                "sensor": self.last.imu,
                "stall": self._last_fast_t,
            },
        ):
            self.counters[f"failsafe_{name}_{change}"] += 1
            text = mp.failsafe_text(name) if change == "tripped" else mp.failsafe_cleared_text(name)
            self._texts.append(text)
            log.warning("robot %d failsafe %s %s at t=%.2f", self.id, name, change, t)

    def _watch(self) -> None:
        while not self._stop.wait(0.2):
            if (
                time.monotonic() - self._loop_wall > self.cfg.failsafe.stall_timeout_s
                and self.armed
            ):
                self.counters["stall_watchdog"] += 1
                self._disable_thrusters()

    def _disable_thrusters(self) -> None:
        cmd = allocate(
            np.zeros(3),
            np.zeros(3),
            thrust_max=self.cfg.model.thrust_max_n,
            yaw_limit_rad=math.radians(self.cfg.model.nozzle_yaw_limit_deg),
            previous=self.jets,
        )
        self.counter = (self.counter + 1) % 16
        for sp in setpoints(cmd, self.counter, False):
            self._send_can(thrusters.encode(sp))

    # ------------------------------------------------------------------ telemetry
    def _telemetry(self, t: float) -> None:
        mav = self.mav
        if mav is None:
            return
        self._telemetry_n += 1
        n = self._telemetry_n
        if n % 10 == 1:
            mav.heartbeat(self.stage, self.armed)
            present = mp.SENSORS_ALL
            healthy = present
            if self.health.reason is not None:
                healthy &= ~mp.SENSOR_EKF
            if self.esc_faults:
                healthy &= ~mp.SENSOR_THRUSTERS
            load = min(1000, int(1000 * self.scheduler.tasks[0].worst_run / 0.02))
            mav.sys_status(present, healthy, load)
            sd = float(np.sqrt(np.sum(self.ekf.position_sd**2)))
            mav.named_float(t, mp.NamedFloat.EKF_PSTD, sd)
            mav.named_float(t, mp.NamedFloat.SPEED_SP, self.speed)
            mav.named_int(t, mp.NamedInt.TARGET_N, self._locked_count())
        if n % 2 == 1:
            imu = self.imu
            rpy = (imu.attitude_rad[0], imu.attitude_rad[1], self.ekf.yaw) if imu else (0, 0, 0)
            rates = imu.gyro_rad_s if imu else (0.0, 0.0, 0.0)
            mav.attitude(t, rpy, rates)
            mav.local_position(t, self.ekf.position, self.ekf.velocity)
        for text in self._texts:
            mav.text(text)
        self._texts.clear()
        mav.poll(self._on_command)

    def _locked_count(self) -> int:
        return sum(1 for i in self.brain.targets.values() if i.flag is TargetFlag.SEARCHED)

    def _on_command(self, msg: Any) -> mp.Refusal | None:
        cmd = msg.command
        if cmd == mp.mav.MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.param1 not in (0.0, 1.0):
                return mp.Refusal.BAD_PARAM
            self.armed = msg.param1 == 1.0
            if not self.armed:
                self.searching = False
            log.info("robot %d %s", self.id, "armed" if self.armed else "disarmed")
        elif cmd == mp.mav.MAV_CMD_MISSION_START:
            if not self.armed:
                return mp.Refusal.NOT_NOW
            self.searching, self.returning = True, False
            self._texts.append(mp.stage_text(Stage.CRUISE))
        elif cmd == mp.mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.returning, self.searching = True, False
            self._texts.append(mp.stage_text(Stage.RETURN))
        elif cmd == mp.mav.MAV_CMD_DO_CHANGE_SPEED:
            v = msg.param2
            if v == -2:
                self.speed = self.cfg.model.max_speed_m_s
            elif v != -1:
                if not 0 < v <= self.cfg.model.max_speed_m_s:
                    return mp.Refusal.BAD_PARAM
                self.speed = float(v)
        else:
            return mp.Refusal.UNSUPPORTED
        return None

    # ------------------------------------------------------------------ status
    def _publish_status(self, t: float) -> None:
        counters = dict(self.counters)
        counters.update({f"ekf_rejected_{k}": v for k, v in self.ekf.rejected.items()})
        counters["ekf_late_dropped"] = self.ekf.late_dropped
        counters["can_frames_sent"] = self.can_frames
        counters["modem_frames_sent"] = self.mesh.modem_frames
        counters.update({f"modem_rejected_{k}": v for k, v in self.modem_rejects.items()})
        counters.update({f"mesh_rejected_{k}": v for k, v in self.mesh.rejected.items()})
        if self.mav:
            counters.update({f"mavlink_command_{k}": v for k, v in self.mav.commands.items()})
            counters.update({f"mavlink_rx_{k}": v for k, v in self.mav.received().items()})
            counters["mavlink_sent"] = sum(self.mav.sent.values())
        est = tuple(float(v) for v in self.ekf.position)
        sd = float(np.sqrt(np.sum(self.ekf.position_sd**2)))
        self.mesh.publish_status(
            m.AgentStatus(t, self.id, int(self.stage), self.scheduler.figures(), counters, est, sd)
        )
