"""The flight-in-the-loop controller: a planner moves MAVLink vehicles, the network model scores the
positions they report.

Sequence (`run_controller`): connect → heartbeats → telemetry intervals → HOME_POSITION frames →
take-off per flavour (skipped for vehicles already flying) → fly to the planner's initial
positions → for each instant, timed in VEHICLE time (`time_boot_ms`, so sim speed factors work):

1. read the reported positions (start of the instant), advance the UEs to instant t;
2. planner(UEs_t, reported xy, t) → clamped setpoints (area, altitude band, max step), streamed
   at `setpoint_rate_hz` until the instant ends (`setpoints="step"`, the default); with
   `"trajectory"` a hop that continues a vehicle's motion is streamed as a position + velocity
   trajectory that ends at rest on the setpoint by the instant's end where the limits allow
   (`uavctl.trajectory`), any other as the setpoint itself;
3. at the end of the instant read the reported positions again and score them: sum rate with
   the scenario's fading at t, per-UAV rewards (`sequential_rewards`, before = reported at the
   start, after = reported at the end), UEs per base station; write the row.

This mirrors `uavctl eval` (plan at t, score the new positions against the UEs of t), except
that the positions scored are where the vehicles really got to.

A vehicle whose heartbeat is older than `lost_timeout_s` is marked lost: it keeps its last
reported position in the network model, the planner's move for it is replaced by "stay", and no
new setpoint is sent. When it answers again (or restarts: `time_boot_ms` went back) its frame is
rebuilt from the new HOME_POSITION and it is taken off / put in position mode again; once back at
the working altitude it moves with the others. Link supervision, the vehicle clock and the
mode / progress checks live in `uavctl.fleet`, take-off and transit in `uavctl.flight_phases`,
the run directory in `uavctl.recording`. (Over 500 lines: the in-loop learning hooks stay here
until the planner interface of issue 11.3 replaces their pokes at planner internals.)

A run never ends in a traceback: whatever stops it (a signal, a vehicle out of its mode, a
stopped clock, an error) becomes one line in `summary.json`'s `reason` (`completed: false`), the
vehicles that answer hold (or land), and the exception goes to the caller, which prints it.
"""

from __future__ import annotations

import math
import signal
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uavctl.fleet import (
    SPEED_LIMIT_MARGIN,
    Fleet,
    FleetVehicle,
    LinkStatus,
    RunAbortedError,
    VehicleClock,
    VehicleStalledError,
)
from uavctl.flight_phases import take_off, transit
from uavctl.mavlink import (
    AreaBox,
    Flavour,
    FleetLink,
    ScenarioFrame,
    SetpointStreamer,
    SigningConfig,
    VehicleSpec,
    clamp_setpoint,
    hold,
    land,
)
from uavctl.recording import TLOG, RunRecorder, row_dict, run_metadata
from uavctl.trajectory import MotionLimits, continues_motion

__all__ = [
    "Controller",
    "LearnConfig",
    "LinkStatus",
    "RunAbortedError",
    "RunConfig",
    "RunResult",
    "VehicleClock",
    "VehicleStalledError",
    "run_controller",
]

DEFAULT_SETPOINT_RATE_HZ = 20.0  # wall; PX4 needs > 2 Hz, the issue asks ≥ 10 Hz
DEFAULT_HEARTBEAT_TIMEOUT_S = 15.0
DEFAULT_LOST_TIMEOUT_S = 3.0  # wall: the GCS side of a link is wall-clock
DEFAULT_TAKEOFF_TIMEOUT_S = 180.0
DEFAULT_TRANSIT_TIMEOUT_S = 300.0  # wall, for the flight to the initial positions
STALL_TIMEOUT_S = 30.0  # wall, while ticking: vehicle time did not advance (all silent) → abort
TICK_S = 0.02  # wall period of the control loop (lost checks, clock, live view)
MAX_STEP_FACTOR = 1.0  # per-instant max step = factor × scenario step (what 1 instant can fly)
MS_PER_S = 1000.0
SETPOINT_MODES = ("step", "trajectory")  # the first is the default
# Trajectory setpoints (docs/controller.md, "Trajectory setpoints"): sampled this far ahead of
# the vehicle clock (the autopilot's velocity/attitude lag), cruising at the scenario's mean speed
# (one step per instant: faster arrives early and leaves more speed to kill at the next turn).
TRAJECTORY_LEAD_S = 0.6
TRAJECTORY_SPEED_FACTOR = 1.0
TRAJECTORY_MAX_SPEED_V_M_S = 2.0


class StopRequested(Exception):  # noqa: N818 - a signal, not an error
    """SIGTERM (or SIGINT) asked the run to stop: hold (or land) and close the log."""


@dataclass
class LearnConfig:
    """`run --learn`: online DQN learning from the flown instants (`uavctl.train.online`)."""

    out_dir: Path
    every_k_instants: int = 0  # also write the bundle every K instants (0: only at the end)
    overrides: dict[str, Any] = field(default_factory=dict)  # LearnSettings fields
    command: list[str] = field(default_factory=list)


@dataclass
class RunConfig:
    scenario_path: Path
    planner_spec: str
    vehicles: list[str]
    out_dir: Path
    instants: int | None = None
    flavour: Flavour | None = None
    signing_key: Path | None = None
    land_at_end: bool = False
    require_fence: bool = True  # a vehicle refusing the area geofence stops the run before take-off
    setpoint_rate_hz: float = DEFAULT_SETPOINT_RATE_HZ
    setpoints: str = SETPOINT_MODES[0]
    trajectory_lead_s: float = TRAJECTORY_LEAD_S
    heartbeat_timeout_s: float = DEFAULT_HEARTBEAT_TIMEOUT_S
    lost_timeout_s: float = DEFAULT_LOST_TIMEOUT_S
    takeoff_timeout_s: float = DEFAULT_TAKEOFF_TIMEOUT_S
    transit_timeout_s: float = DEFAULT_TRANSIT_TIMEOUT_S
    live: bool = True
    seed: int | None = None  # walk + fading seed (default: the scenario's), for held-out walks
    learn: LearnConfig | None = None
    extra_metadata: dict[str, Any] = field(default_factory=dict)


@dataclass
class RunResult:
    out_dir: Path
    summary: dict[str, Any]


class Controller:
    """Owns the fleet, the streamer and the recorder for one run."""

    def __init__(self, config: RunConfig) -> None:
        from uavctl.evaluation import channel_seeds
        from uavctl.planners import make_planner, planner_label, planning_context
        from uavctl.scenario import load_scenario

        self.config = config
        if config.setpoints not in SETPOINT_MODES:
            raise ValueError(f"setpoints must be one of {SETPOINT_MODES}, got {config.setpoints!r}")
        self.scenario = scenario = load_scenario(config.scenario_path)
        if len(config.vehicles) != scenario.n_uavs:
            raise ValueError(
                f"scenario {scenario.name!r} has {scenario.n_uavs} UAVs but "
                f"{len(config.vehicles)} --vehicle given"
            )
        self.specs = [VehicleSpec.parse(v) for v in config.vehicles]
        self.context = planning_context(scenario)
        self.planner = make_planner(config.planner_spec, self.context, scenario)
        self.planner_label = planner_label(config.planner_spec)
        self.network = self.context.network
        self.n_instants = config.instants or scenario.instants
        if self.n_instants < 1:
            raise ValueError(f"--instants must be ≥ 1, got {self.n_instants}")
        self.walk_seed, self.fading_seed = channel_seeds(scenario, config.seed)
        self.ue_xy_m = scenario.ue_trajectory(self.n_instants, self.walk_seed)  # (T, U, 2)
        self.area = AreaBox(0.0, scenario.width_m, 0.0, scenario.height_m)
        self.band_m = tuple(scenario.uav_altitude_band_m)
        self.max_step_m = MAX_STEP_FACTOR * scenario.uav_step_m
        self.trajectory_speed_m_s = (
            TRAJECTORY_SPEED_FACTOR * scenario.uav_step_m / scenario.instant_s
        )
        self.trajectory_hops = 0  # hops flown on a trajectory (the others: step setpoints)
        self.altitude_m = float(scenario.uav_altitude_m)
        self.frame = ScenarioFrame(
            scenario.origin.latitude_deg, scenario.origin.longitude_deg, scenario.origin.altitude_m
        )
        self.n_bs = scenario.n_uavs + self.network.n_gbs
        self.recorder = RunRecorder(config.out_dir, scenario.n_uavs, self.n_bs)
        self.fleet_link: FleetLink | None = None
        self.streamer: SetpointStreamer | None = None
        self.fleet: Fleet | None = None
        self._sigterm = _SigtermGuard()
        self.instants_completed = 0
        self.sum_rates_bps: list[float] = []
        n = scenario.n_uavs
        self.rates_hz: list[list[float]] = [[] for _ in range(n)]
        self.echo_rates_hz: list[list[float]] = [[] for _ in range(n)]
        self.echo_errors_m: list[list[float]] = [[] for _ in range(n)]
        self.errors_m: list[list[float]] = [[] for _ in range(n)]
        self._bar: Any = None
        self.initial_source = ""
        self.learner: Any = None  # uavctl.train.online.OnlineLearner with --learn
        if config.learn is not None:
            self._make_learner(config.learn)

    # --- online learning (--learn): the only place the controller touches uavctl.train ---
    def _make_learner(self, learn: LearnConfig) -> None:
        from uavctl.planners import PolicyPlanner

        if not isinstance(self.planner, PolicyPlanner):
            raise ValueError("--learn needs a dqn:PATH planner (a policy bundle to learn from)")
        self.policy_planner = self.planner
        bundle = self.planner.policy_bundle()
        if learn.every_k_instants < 0:
            raise ValueError(f"--learn-every-k must be ≥ 0, got {learn.every_k_instants}")
        if bundle.path is not None and Path(learn.out_dir).resolve() == bundle.path.resolve():
            raise ValueError("--learn-out must not be the bundle that is flown (its parent)")
        from uavctl.train.online import LearnSettings, OnlineLearner  # lazy: torch only here

        settings = LearnSettings.from_bundle(bundle, **learn.overrides)
        self.learner = OnlineLearner(
            bundle,
            settings,
            learn.out_dir,
            self.config.out_dir,
            every_k_instants=learn.every_k_instants,
            command=learn.command,
        )
        self.learner.open_log(self.recorder.out_dir, self.scenario.n_uavs)

    def _learn_act(self, start_xy_m: np.ndarray, planned: np.ndarray) -> np.ndarray:
        """ε-greedy over the planner's actions → planned positions (clamped again later)."""
        actions = self.learner.explore(self.policy_planner.chosen_actions())
        return self.policy_planner.apply_actions(start_xy_m, actions)

    def _learn_observe(self, t: int, start_xyz: np.ndarray, statuses: list[LinkStatus]) -> Any:
        return self.policy_planner.observation(start_xyz[:, :2], self.ue_xy_m[t], t), np.array(
            [s is LinkStatus.OK for s in statuses]
        )

    def _learn_step(
        self, t: int, prev: dict[str, Any] | None, obs: np.ndarray, ok: np.ndarray
    ) -> None:
        """At the start of instant t: complete instant t−1's transition (next obs = obs_t)."""
        if prev is None:
            return
        window = self.learner.add_transitions(
            t - 1, prev["obs"], prev["actions"], prev["rewards"], obs, prev["ok"] & ok
        )
        written = ""
        k = self.learner.every_k
        if k and t % k == 0:
            written = str(self.learner.save(t, final=False))
        self.learner.log_instant(t - 1, window, prev["explored"], written)

    def _learn_finish(self) -> None:
        from uavctl.train.online import TRANSITIONS_NPZ

        learner = self.learner
        try:
            learner.drain()
            if learner.transitions:
                out = learner.save(self.instants_completed, final=True)
                self.recorder.event("learned_bundle", path=str(out), **learner.stats())
                self._note(f"learned bundle: {out}")
            learner.save_transitions(self.recorder.out_dir / TRANSITIONS_NPZ)
        except Exception as exc:  # the run's log must still close
            self.recorder.event("learn_failed", error=f"{type(exc).__name__}: {exc}")
            self._note(f"writing the learned bundle failed: {exc}")
        finally:
            learner.close()

    # --- metadata ---
    def _policy_json(self) -> Path | None:
        # the bundle the planner loaded: a shipped name (`dqn:dqn-gain-ens`) resolves elsewhere
        # than the working directory
        bundle_path = getattr(getattr(self.planner, "bundle", None), "path", None)
        if bundle_path is not None:
            return Path(bundle_path) / "policy.json"
        spec = self.config.planner_spec
        if spec.startswith("dqn:"):
            return Path(spec[4:]) / "policy.json"
        return None

    def _initial_positions(self) -> np.ndarray:
        from uavctl.planners import initial_uav_positions

        bundle = getattr(self.planner, "bundle", None)
        stored = getattr(bundle, "initial_uav_xy_m", None) if bundle is not None else None
        if stored is not None and np.asarray(stored).shape == (self.scenario.n_uavs, 2):
            self.initial_source = "policy bundle (initial_uav_xy_m)"
            return np.asarray(stored, dtype=np.float64)
        self.initial_source = "exhaustive optimum at t = 0"
        return initial_uav_positions(self.context, self.ue_xy_m[0])

    def _write_metadata(self, initial_xy_m: np.ndarray) -> None:
        cfg = self.config
        run = run_metadata(
            scenario=self.scenario,
            scenario_path=cfg.scenario_path,
            planner_spec=cfg.planner_spec,
            planner_label=self.planner_label,
            policy_json=self._policy_json(),
            n_bs=self.n_bs,
            gbs_xy_m=np.asarray(self.network.gbs_xy_m).reshape(-1, 2).tolist(),
            vehicles=[str(v) for v in self.specs],
            flavour=None if cfg.flavour is None else str(cfg.flavour),
            signing=cfg.signing_key is not None,
            horizon_instants=self.n_instants,
            walk_seed=self.walk_seed,
            fading_seed=self.fading_seed,
            n_ues=int(self.ue_xy_m.shape[1]),
            altitude_band_m=list(self.band_m),
            max_step_m=self.max_step_m,
            altitude_m=self.altitude_m,
            initial_uav_xy_m=np.asarray(initial_xy_m).tolist(),
            initial_uav_xy_source=self.initial_source,
            setpoint_rate_hz=cfg.setpoint_rate_hz,
            extra={
                "setpoints": cfg.setpoints,
                **(
                    {
                        "trajectory": {
                            "lead_s": cfg.trajectory_lead_s,
                            "speed_m_s": self.trajectory_speed_m_s,
                            "accel": "each vehicle's own limit (events.jsonl: accel_limit)",
                        }
                    }
                    if cfg.setpoints == "trajectory"
                    else {}
                ),
                **(
                    {"learning": {"out": str(self.learner.out_dir), **self.learner.stats()}}
                    if self.learner is not None
                    else {}
                ),
                **cfg.extra_metadata,
            },
        )
        self.recorder.write_metadata(run, cfg.scenario_path, self._policy_json())

    @property
    def vehicles(self) -> list[FleetVehicle]:
        return [] if self.fleet is None else self.fleet.vehicles

    def _reported_xyz(self, v: FleetVehicle) -> tuple[float, float, float]:
        assert self.fleet is not None
        return self.fleet.reported_xyz(v)

    def _send(self, v: FleetVehicle, xyz_m: tuple[float, float, float]) -> None:
        assert self.fleet is not None
        self.fleet.send(v, xyz_m)

    def _send_hop(
        self,
        v: FleetVehicle,
        goal_xyz_m: tuple[float, float, float],
        start_xyz_m: tuple[float, float, float],
        end_ms: float,
    ) -> bool:
        """Stream one instant's setpoint; True when it went as a trajectory.

        A trajectory needs the vehicle's acceleration limit (read at connect: nothing is
        assumed) and a hop that continues its motion (`uavctl.trajectory.continues_motion`)."""
        assert self.fleet is not None
        fleet = self.fleet
        accel = v.accel_limit_m_s2
        if self.config.setpoints == "trajectory" and accel is not None:
            start_ned = v.frame.xyz_to_ned(*start_xyz_m)
            goal_ned = v.frame.xyz_to_ned(*goal_xyz_m)
            if continues_motion(fleet.reported_velocity_ned(v), start_ned, goal_ned):
                limits = MotionLimits(
                    max_speed_h_m_s=min(self.trajectory_speed_m_s, fleet.speed_limit_m_s),
                    max_accel_m_s2=accel,
                    max_speed_v_m_s=TRAJECTORY_MAX_SPEED_V_M_S,
                )
                fleet.send_trajectory(
                    v,
                    goal_xyz_m,
                    start_xyz_m,
                    limits=limits,
                    arrive_by_s=end_ms / MS_PER_S,
                    lead_s=self.config.trajectory_lead_s,
                )
                return True
        fleet.send(v, goal_xyz_m)
        return False

    def _tick(self) -> float:
        """One control-loop tick: supervise links, advance the vehicle clock."""
        assert self.fleet is not None
        elapsed = self.fleet.tick()
        if self.fleet.clock.stalled_s() > STALL_TIMEOUT_S:
            raise RunAbortedError(
                f"vehicle time has not advanced for {STALL_TIMEOUT_S:.0f} s (every vehicle silent?)"
            )
        return elapsed

    def _wait_vehicle_time(self, until_ms: float, on_tick: Callable[[], None] | None) -> float:
        while True:
            elapsed = self._tick()
            if on_tick is not None:
                on_tick()
            if elapsed >= until_ms:
                return elapsed
            time.sleep(TICK_S)

    # --- live view ---
    def _note(self, text: str) -> None:
        if self._bar is not None:
            self._bar.write(text)
        else:
            print(text, file=sys.stderr)

    def _refresh_view(self, sum_rate_bps: float | None) -> None:
        if self._bar is None or self.fleet is None:
            return
        errors = self.fleet.position_errors_m()
        parts = []
        if sum_rate_bps is not None:
            parts.append(f"sum {sum_rate_bps / 1e9:.3f} Gbps")
        for v, e in zip(self.vehicles, errors, strict=True):
            parts.append(f"v{v.index} {v.status.value} err {e:.1f}m")
        self._bar.set_postfix_str(" | ".join(parts), refresh=False)

    # --- the run ---
    def run(self) -> RunResult:
        from tqdm import tqdm

        cfg = self.config
        interrupted_reason: str | None = None
        error: BaseException | None = None
        initial_xy = self._initial_positions()
        self._write_metadata(initial_xy)
        signing = SigningConfig.from_file(cfg.signing_key) if cfg.signing_key else None
        try:
            with _stop_on_sigterm(self._sigterm):
                self.fleet_link = FleetLink(
                    self.specs, signing=signing, tlog_path=self.recorder.out_dir / TLOG
                )
                self.streamer = SetpointStreamer(rate_hz=cfg.setpoint_rate_hz)
                self.fleet_link.wait_heartbeats(cfg.heartbeat_timeout_s)
                s = self.scenario
                self.fleet = Fleet(
                    self.fleet_link,
                    self.streamer,
                    self.recorder,
                    self.frame,
                    altitude_m=self.altitude_m,
                    lost_timeout_s=cfg.lost_timeout_s,
                    flavour=cfg.flavour,
                    speed_limit_m_s=SPEED_LIMIT_MARGIN * s.uav_step_m / s.instant_s,
                    note=self._note,
                    read_accel_limit=cfg.setpoints == "trajectory",
                )
                self.fleet.connect()
                self._install_fences()
                self._take_off()
                self._bar = tqdm(
                    total=self.n_instants, unit="instant", disable=not cfg.live, dynamic_ncols=True
                )
                self._transit(initial_xy)
                self._fly_instants()
        except (StopRequested, KeyboardInterrupt):
            interrupted_reason = "stopped by signal"
        except BaseException as exc:  # recorded, then re-raised after the safe stop
            interrupted_reason = f"{type(exc).__name__}: {exc}"
            error = exc
        finally:
            self._safe_stop()
            if self.learner is not None:
                self._learn_finish()
            summary = self._summary(interrupted_reason)
            self.recorder.event("stop", reason=interrupted_reason or "completed")
            self.recorder.finish(summary)
            if self._bar is not None:
                self._bar.close()
            if self.streamer is not None:
                self.streamer.close()
            if self.fleet_link is not None:
                self.fleet_link.close()
        if error is not None:
            raise error
        return RunResult(self.recorder.out_dir, summary)

    def _install_fences(self) -> None:
        """Each vehicle's own geofence: the area and altitude band (uavctl/mavlink/mission.py)."""
        from uavctl.mavlink.mission import install_area_fence

        refused = []
        for v in self.vehicles:
            home_height_m = v.frame.origin_xyz_m[2]
            band_m = (self.band_m[0] - home_height_m, self.band_m[1] - home_height_m)
            flavour = Flavour(self.config.flavour or v.link.state().flavour or Flavour.PX4)
            report = install_area_fence(v.link, self.frame, self.area, band_m, flavour)
            self.recorder.event("geofence", vehicle=v.index, **report.as_event())
            if not report.ok:
                refused.append(f"{v.link.name}: {report.error}")
        if refused and self.config.require_fence:
            raise RunAbortedError(
                "geofence refused, not flown (--fly-unfenced flies anyway): " + "; ".join(refused)
            )
        for text in refused:
            self._note(f"flying without an autopilot geofence: {text}")

    def _take_off(self) -> None:
        assert self.streamer is not None and self.fleet is not None
        take_off(
            self.fleet,
            self.streamer,
            self.altitude_m,
            timeout_s=self.config.takeoff_timeout_s,
            tick=self._tick,
        )

    def _transit(self, initial_xy_m: np.ndarray) -> None:
        """Fly every vehicle to the initial positions at the scenario altitude (clamped carrot)."""
        assert self.fleet is not None

        def on_tick() -> None:
            self._refresh_view(None)
            if self._bar is not None:
                self._bar.refresh()

        transit(
            self.fleet,
            [(float(x), float(y), self.altitude_m) for x, y in initial_xy_m],
            area=self.area,
            band_m=self.band_m,
            timeout_s=self.config.transit_timeout_s,
            tick=self._tick,
            on_tick=on_tick,
        )

    def _fly_instants(self) -> None:
        from uavctl.netmodel import evaluate, fading_gains
        from uavctl.netmodel.reward import REWARDS, sequential_rewards

        assert self.streamer is not None and self.fleet is not None
        fleet = self.fleet
        instant_ms = self.scenario.instant_s * MS_PER_S
        # the network model's compiled kernels load (a fresh install: compile) on first use:
        # before the first instant, not inside it, where it made instant 0 late by ~1.5 s
        warm_xyz = np.array([self._reported_xyz(v) for v in self.vehicles])
        evaluate(self.network, self.ue_xy_m[0], warm_xyz)
        sequential_rewards(self.network, self.ue_xy_m[0], warm_xyz, warm_xyz)
        start_ms = self._tick()
        self.planner.reset(np.array([self._reported_xyz(v)[:2] for v in self.vehicles]))
        wall0 = time.monotonic()
        last_sum: float | None = None
        learn_prev: dict[str, Any] | None = None
        for t in range(self.n_instants):
            t_start_ms = start_ms + t * instant_ms
            wall_start = time.monotonic()
            start_xyz = np.array([self._reported_xyz(v) for v in self.vehicles])
            boot_start_s = [fleet.boot_time_s(v) for v in self.vehicles]
            echoes_start = [fleet.echo_count(v) for v in self.vehicles]
            ue = self.ue_xy_m[t]
            statuses = [v.status for v in self.vehicles]
            if self.learner is not None:
                learn_obs, learn_ok = self._learn_observe(t, start_xyz, statuses)
                self._learn_step(t, learn_prev, learn_obs, learn_ok)
                self.policy_planner.set_weights(self.learner.weights())  # act with the latest
            planned = np.asarray(self.planner.plan(ue, start_xyz[:, :2].copy(), t), dtype=float)
            if self.learner is not None:
                planned = self._learn_act(start_xyz[:, :2], planned)
            actions = self.planner.chosen_actions()
            commanded = np.empty((len(self.vehicles), 3))
            for v in self.vehicles:
                j = v.index
                if statuses[j] is not LinkStatus.OK:
                    # not a moving agent: stays where it is (last known / current setpoint)
                    commanded[j] = v.commanded_xyz_m if v.commanded_xyz_m else start_xyz[j]
                    continue
                target = (float(planned[j, 0]), float(planned[j, 1]), self.altitude_m)
                setpoint = clamp_setpoint(
                    target,
                    tuple(start_xyz[j]),
                    area=self.area,
                    height_band_m=self.band_m,
                    max_step_m=self.max_step_m,
                )
                commanded[j] = setpoint.xyz_m
                start_j = (float(start_xyz[j, 0]), float(start_xyz[j, 1]), float(start_xyz[j, 2]))
                on_path = self._send_hop(v, setpoint.xyz_m, start_j, t_start_ms + instant_ms)
                self.trajectory_hops += on_path
            end_ms = self._wait_vehicle_time(
                t_start_ms + instant_ms, lambda s=last_sum: self._refresh_view(s)
            )
            wall_s = max(time.monotonic() - wall_start, 1e-9)
            end_xyz = np.array([self._reported_xyz(v) for v in self.vehicles])
            # network model on the REPORTED positions (3-D: the real heights count)
            h = fading_gains(self.fading_seed, t, len(ue), self.n_bs, self.scenario.fading)
            snap = evaluate(self.network, ue, end_xyz, h)
            rewards, stages = sequential_rewards(self.network, ue, start_xyz, end_xyz, h)
            ues_per_bs = snap.ues_per_bs(self.n_bs)
            values: dict[str, Any] = {
                "instant": t,
                "vehicle_time_start_s": t_start_ms / MS_PER_S,
                "vehicle_time_end_s": end_ms / MS_PER_S,
                "wall_time_s": time.monotonic() - wall0,
                "sum_rate_bps": snap.sum_rate_bps,
                "sum_rate_before_moves_bps": float(stages[0]),
            }
            for v in self.vehicles:
                j = v.index
                p = f"uav{j}_"
                rate = self.streamer.achieved_rate_hz(v.link)
                error = float(np.linalg.norm(end_xyz[j] - commanded[j]))
                echo_rate = math.nan
                echo_error = math.nan
                if v.echoes:
                    echoes_now = fleet.echo_count(v) - echoes_start[j]
                    echo_rate = echoes_now / wall_s
                    echoed = fleet.echoed_xyz(v)
                    # only an echo of this instant: a vehicle that stopped echoing (HOLD) has no
                    # error to report, not the distance to a stale target
                    if echoed is not None and echoes_now > 0 and statuses[j] is LinkStatus.OK:
                        echo_error = math.dist(echoed, tuple(commanded[j]))
                for a, axis in enumerate("xyz"):
                    values[p + f"start_{axis}_m"] = float(start_xyz[j, a])
                    values[p + f"{axis}_m"] = float(end_xyz[j, a])
                    values[p + f"cmd_{axis}_m"] = float(commanded[j, a])
                values[p + "plan_x_m"] = float(planned[j, 0])
                values[p + "plan_y_m"] = float(planned[j, 1])
                values[p + "error_m"] = error
                values[p + "action"] = "" if actions is None else int(np.asarray(actions)[j])
                values[p + "reward"] = float(rewards[j])
                values[p + "sum_rate_after_move_bps"] = float(stages[j + 1])
                values[p + "link"] = statuses[j].value
                values[p + "setpoint_rate_hz"] = rate
                values[p + "echo_rate_hz"] = echo_rate
                values[p + "echo_error_m"] = echo_error
                values[p + "boot_start_s"] = boot_start_s[j]
                values[p + "boot_end_s"] = fleet.boot_time_s(v)
                if statuses[j] is LinkStatus.OK:
                    self.rates_hz[j].append(rate)
                    self.errors_m[j].append(error)
                if v.echoes:
                    self.echo_rates_hz[j].append(echo_rate)
                    if math.isfinite(echo_error):
                        self.echo_errors_m[j].append(echo_error)
            for k in range(self.n_bs):
                values[f"bs{k}_ues"] = int(ues_per_bs[k])
            with self._sigterm.atomic():  # row, UEs and the count together, or none of them
                self.recorder.write_instant(row_dict(self.recorder.columns, values), ue)
                self.instants_completed = t + 1
                self.sum_rates_bps.append(snap.sum_rate_bps)
            if self.learner is not None:
                learn_prev = {
                    "obs": learn_obs,
                    "actions": np.asarray(actions, dtype=np.int64).copy(),
                    # the bundle's own reward of the same stages (the recorded one is paper's)
                    "rewards": REWARDS[self.learner.settings.args.reward](stages[:-1], stages[1:]),
                    "ok": learn_ok,
                    "explored": self.learner.last_explored.copy(),
                }
            last_sum = snap.sum_rate_bps
            self._refresh_view(last_sum)
            if self._bar is not None:
                self._bar.update(1)

    def _safe_stop(self) -> None:
        """Every reachable vehicle holds (or lands with --land); streaming stops first."""
        if self.streamer is None:
            return
        for v in self.vehicles:
            self.streamer.clear(v.link)
        for v in self.vehicles:
            if v.link.is_lost(self.config.lost_timeout_s):
                continue
            try:
                if self.config.land_at_end:
                    land(v.link)
                else:
                    hold(v.link, flavour=v.flavour)
                self.recorder.event("land" if self.config.land_at_end else "hold", vehicle=v.index)
            except (RuntimeError, TimeoutError, OSError) as exc:
                self.recorder.event("stop_command_failed", vehicle=v.index, error=str(exc))

    def _summary(self, interrupted_reason: str | None) -> dict[str, Any]:
        def stats(values: list[float]) -> dict[str, float | None]:
            if not values:
                return {"mean": None, "min": None, "max": None}
            arr = np.asarray(values)
            return {"mean": float(arr.mean()), "min": float(arr.min()), "max": float(arr.max())}

        completed = interrupted_reason is None and self.instants_completed == self.n_instants
        return {
            "scenario_content_hash": self.scenario.content_hash,
            "planner": self.config.planner_spec,
            "planner_label": self.planner_label,
            "instants_requested": self.n_instants,
            "instants_completed": self.instants_completed,
            "completed": completed,
            "interrupted": not completed,
            "reason": interrupted_reason,
            "mean_sum_rate_bps": (
                float(np.mean(self.sum_rates_bps)) if self.sum_rates_bps else None
            ),
            # sent by the controller (wall Hz) beside what each vehicle echoed back: its
            # POSITION_TARGET_LOCAL_NED stream rate and the distance of the echoed target from
            # the commanded one (None: the vehicle does not echo)
            "setpoint_rate_hz": [stats(r) for r in self.rates_hz],
            "setpoint_echo_rate_hz": [stats(r) for r in self.echo_rates_hz],
            "setpoint_echo_error_m": [stats(e) for e in self.echo_errors_m],
            "position_error_m": [stats(e) for e in self.errors_m],
            "setpoints": self.config.setpoints,
            "trajectory_hops": self.trajectory_hops,
            "lost_events": 0 if self.fleet is None else self.fleet.lost_events,
            **({"learning": self.learner.stats()} if self.learner is not None else {}),
        }


class _SigtermGuard:
    """SIGTERM → StopRequested, except inside `atomic()`: there it is held until the block ends,
    so an instant's row, its UE positions and the completed count are written together."""

    def __init__(self) -> None:
        self._depth = 0
        self._pending: str | None = None

    def handler(self, signum: int, _frame: Any) -> None:
        if self._depth:
            self._pending = f"signal {signum}"
            return
        raise StopRequested(f"signal {signum}")

    @contextmanager
    def atomic(self) -> Iterator[None]:
        self._depth += 1
        try:
            yield
        finally:
            self._depth -= 1
        if not self._depth and self._pending is not None:
            reason, self._pending = self._pending, None
            raise StopRequested(reason)


@contextmanager
def _stop_on_sigterm(guard: _SigtermGuard) -> Iterator[None]:
    """Turn SIGTERM into StopRequested in the main thread (Ctrl-C already raises)."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, guard.handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_controller(config: RunConfig) -> RunResult:
    return Controller(config).run()
