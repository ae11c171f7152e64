"""The flight-in-the-loop controller: a planner moves MAVLink vehicles, the network model scores the
positions they report.

Sequence (`run_controller`): connect → heartbeats → telemetry intervals → HOME_POSITION frames →
take-off per flavour (skipped for vehicles already flying) → fly to the planner's initial
positions → for each instant, timed in VEHICLE time (`time_boot_ms`, so sim speed factors work):

1. read the reported positions (start of the instant), advance the UEs to instant t;
2. planner(UEs_t, reported xy, t) → clamped setpoints (area, altitude band, max step), streamed
   at `setpoint_rate_hz` until the instant ends;
3. at the end of the instant read the reported positions again and score them: sum rate with
   the scenario's fading at t, per-UAV rewards (`sequential_rewards`, before = reported at the
   start, after = reported at the end), UEs per base station; write the row.

This mirrors `uavctl eval` (plan at t, score the new positions against the UEs of t), except
that the positions scored are where the vehicles really got to.

A vehicle whose heartbeat is older than `lost_timeout_s` is marked lost: it keeps its last
reported position in the network model, the planner's move for it is replaced by "stay", and no
new setpoint is sent. When it answers again (or restarts: `time_boot_ms` went back) its frame is
rebuilt from the new HOME_POSITION and it is taken off / put in position mode again; once back at
the working altitude it moves with the others.
"""

from __future__ import annotations

import math
import signal
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any

import numpy as np

from uavctl.mavlink import (
    AreaBox,
    Flavour,
    FleetLink,
    LinkError,
    PositionTarget,
    ScenarioFrame,
    SetpointStreamer,
    SigningConfig,
    VehicleFrame,
    VehicleLink,
    VehicleSpec,
    clamp_setpoint,
    hold,
    land,
    set_parameter,
)
from uavctl.mavlink.takeoff import start_take_off, wait_take_off
from uavctl.recording import TLOG, RunRecorder, row_dict, sha256_file

DEFAULT_SETPOINT_RATE_HZ = 20.0  # wall; PX4 needs > 2 Hz, the issue asks ≥ 10 Hz
TELEMETRY_RATE_HZ = 10.0  # LOCAL_POSITION_NED, GLOBAL_POSITION_INT (vehicle time)
HOME_REQUEST_RATE_HZ = 0.5
DEFAULT_HEARTBEAT_TIMEOUT_S = 15.0
DEFAULT_LOST_TIMEOUT_S = 3.0  # wall: the GCS side of a link is wall-clock
DEFAULT_TAKEOFF_TIMEOUT_S = 180.0
DEFAULT_TRANSIT_TIMEOUT_S = 300.0  # wall, for the flight to the initial positions
STALL_TIMEOUT_S = 30.0  # wall: vehicle time did not advance (every vehicle silent) → abort
HOME_WAIT_S = 10.0
TICK_S = 0.02  # wall period of the control loop (lost checks, clock, live view)
ARRIVAL_TOLERANCE_M = 5.0  # 3-D distance counting as "at the initial position"
TAKEOFF_TOLERANCE_M = 2.0
TRANSIT_LEAD_M = 100.0  # carrot distance during the transit: the clamp's max step there
MAX_STEP_FACTOR = 1.0  # per-instant max step = factor × scenario step (what 1 instant can fly)
REJOIN_HEIGHT_TOLERANCE_M = 5.0
MS_PER_S = 1000.0
# A UAV must fly one scenario step (e.g. 50 m) within one instant (e.g. 5 s), accelerating and
# braking included: the vehicle's horizontal speed limit is raised to this multiple of the
# scenario's mean speed when it is lower (never lowered).
SPEED_LIMIT_MARGIN = 1.5
# horizontal speed limit parameter per autopilot convention, and its unit in m/s
SPEED_LIMIT_PARAM = {Flavour.PX4: ("MPC_XY_VEL_MAX", 1.0), Flavour.ARDUPILOT: ("WPNAV_SPEED", 0.01)}


class LinkStatus(StrEnum):
    OK = "ok"
    LOST = "lost"
    REJOINING = "rejoining"  # answered again; climbing / switching mode, not moved by the planner


class RunAbortedError(RuntimeError):
    """The run could not go on (vehicle time stopped, every vehicle lost)."""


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


class VehicleClock:
    """Elapsed vehicle time (ms) from `time_boot_ms`, monotone across vehicle restarts.

    It follows the first vehicle that is alive and only adds forward steps of one and the same
    vehicle, so a restarted vehicle (clock back to 0) or a switch of reference adds nothing.
    """

    def __init__(self) -> None:
        self.elapsed_ms = 0.0
        self._ref: int | None = None
        self._last_ms: int | None = None
        self.last_advance_monotonic_s = time.monotonic()

    def update(self, boot_times_ms: list[int | None], alive: list[bool]) -> float:
        ref = next((j for j, a in enumerate(alive) if a and boot_times_ms[j] is not None), None)
        if ref is None:
            return self.elapsed_ms
        now_ms = boot_times_ms[ref]
        assert now_ms is not None
        if ref == self._ref and self._last_ms is not None and now_ms > self._last_ms:
            self.elapsed_ms += now_ms - self._last_ms
            self.last_advance_monotonic_s = time.monotonic()
        self._ref, self._last_ms = ref, now_ms
        return self.elapsed_ms


@dataclass
class _Vehicle:
    index: int
    link: VehicleLink
    frame: VehicleFrame
    status: LinkStatus = LinkStatus.OK
    reboot_count: int = 0
    last_xyz_m: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    commanded_xyz_m: tuple[float, float, float] | None = None
    rejoin_target_height_m: float = math.nan


class Controller:
    """Owns the fleet, the streamer and the recorder for one run."""

    def __init__(self, config: RunConfig) -> None:
        from uavctl.evaluation import channel_seeds
        from uavctl.planners import make_planner, planner_label, planning_context
        from uavctl.scenario import load_scenario

        self.config = config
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
        self.altitude_m = float(scenario.uav_altitude_m)
        self.frame = ScenarioFrame(
            scenario.origin.latitude_deg, scenario.origin.longitude_deg, scenario.origin.altitude_m
        )
        self.n_bs = scenario.n_uavs + self.network.n_gbs
        self.recorder = RunRecorder(config.out_dir, scenario.n_uavs, self.n_bs)
        self.vehicles: list[_Vehicle] = []
        self.fleet: FleetLink | None = None
        self.streamer: SetpointStreamer | None = None
        self.clock = VehicleClock()
        self.instants_completed = 0
        self.sum_rates_bps: list[float] = []
        self.rates_hz: list[list[float]] = [[] for _ in range(scenario.n_uavs)]
        self.errors_m: list[list[float]] = [[] for _ in range(scenario.n_uavs)]
        self.lost_events = 0
        self._bar: Any = None
        self.initial_source = ""
        self.learner: Any = None  # uavctl.train.online.OnlineLearner with --learn
        if config.learn is not None:
            self._make_learner(config.learn)

    # --- online learning (--learn): the only place the controller touches uavctl.train ---
    def _make_learner(self, learn: LearnConfig) -> None:
        bundle = getattr(self.planner, "bundle", None)
        if bundle is None:
            raise ValueError("--learn needs a dqn:PATH planner (a policy bundle to learn from)")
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
        actions = self.learner.explore(self.planner.last_actions)
        self.planner.last_actions = actions
        return self.context.clamp_to_area(start_xy_m + self.planner.moves_m[actions])

    def _learn_observe(self, t: int, start_xyz: np.ndarray, statuses: list[LinkStatus]) -> Any:
        from uavctl.policy import encode_observation

        return encode_observation(
            self.planner.bundle.observation, start_xyz[:, :2], self.ue_xy_m[t], t
        ), np.array([s is LinkStatus.OK for s in statuses])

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
        s = self.scenario
        policy_json = self._policy_json()
        policy: dict[str, Any] | None = None
        if policy_json is not None and policy_json.exists():
            policy = {
                "path": str(policy_json.parent),
                "policy_json_sha256": sha256_file(policy_json),
            }
        run = {
            "created_unix_s": round(time.time(), 3),
            "scenario": {
                "name": s.name,
                "path": str(self.config.scenario_path),
                "file_sha256": sha256_file(self.config.scenario_path),
                "content_hash": s.content_hash,
                "width_m": s.width_m,
                "height_m": s.height_m,
                "instant_s": s.instant_s,
            },
            "planner": {"spec": self.config.planner_spec, "label": self.planner_label},
            "policy": policy,
            "n_uavs": s.n_uavs,
            "n_bs": self.n_bs,
            "gbs_xy_m": np.asarray(self.network.gbs_xy_m).reshape(-1, 2).tolist(),
            "vehicles": [str(v) for v in self.specs],
            "flavour": None if self.config.flavour is None else str(self.config.flavour),
            "signing": self.config.signing_key is not None,
            # what regenerates the UEs exactly: scenario.ue_trajectory(horizon, walk_seed)
            "ue": {
                "horizon_instants": self.n_instants,
                "walk_seed": self.walk_seed,
                "ue_init_seed": s.seeds.ue_init,
                "n_ues": int(self.ue_xy_m.shape[1]),
            },
            "fading": {"model": s.fading, "seed": self.fading_seed},
            "limits": {
                "area_m": [0.0, s.width_m, 0.0, s.height_m],
                "altitude_band_m": list(self.band_m),
                "max_step_m": self.max_step_m,
            },
            "altitude_m": self.altitude_m,
            "initial_uav_xy_m": np.asarray(initial_xy_m).tolist(),
            "initial_uav_xy_source": self.initial_source,
            "setpoint_rate_hz": self.config.setpoint_rate_hz,
            **(
                {"learning": {"out": str(self.learner.out_dir), **self.learner.stats()}}
                if self.learner is not None
                else {}
            ),
            **self.config.extra_metadata,
        }
        self.recorder.write_metadata(run, self.config.scenario_path, policy_json)

    # --- telemetry helpers ---
    def _reported_xyz(self, v: _Vehicle) -> tuple[float, float, float]:
        """Scenario (x, y, z) of the latest LOCAL_POSITION_NED; the last known one if lost."""
        if v.status is not LinkStatus.LOST:
            s = v.link.state()
            if s.has_local_position and s.home is not None:
                v.last_xyz_m = v.frame.ned_to_xyz(s.north_m, s.east_m, s.down_m)
        return v.last_xyz_m

    def _send(self, v: _Vehicle, xyz_m: tuple[float, float, float]) -> None:
        assert self.streamer is not None
        v.commanded_xyz_m = xyz_m
        self.streamer.set_target(v.link, PositionTarget(*v.frame.xyz_to_ned(*xyz_m)))

    def _setup_link(self, link: VehicleLink) -> VehicleFrame:
        for name in ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"):
            link.request_message_interval(name, TELEMETRY_RATE_HZ)
        self._raise_speed_limit(link)
        # A fresh HOME_POSITION: after a restart the old one may still be cached for a moment.
        homes_before = link.message_count("HOME_POSITION")
        link.request_message_interval("HOME_POSITION", HOME_REQUEST_RATE_HZ)
        link.request_message("HOME_POSITION")
        state = link.wait_for(
            lambda s: (
                s.home is not None
                and s.has_local_position
                and link.message_count("HOME_POSITION") > homes_before
            ),
            HOME_WAIT_S,
            "HOME_POSITION",
        )
        assert state.home is not None
        return self.frame.vehicle_frame(state.home)

    def _raise_speed_limit(self, link: VehicleLink) -> None:
        """Let the vehicle fly one scenario step per instant; log (not fail) if it refuses."""
        flavour = self.config.flavour or link.state().flavour or Flavour.PX4
        name, m_s_per_unit = SPEED_LIMIT_PARAM[Flavour(flavour)]
        wanted_m_s = SPEED_LIMIT_MARGIN * self.scenario.uav_step_m / self.scenario.instant_s
        try:
            now_m_s = set_parameter(link, name, wanted_m_s / m_s_per_unit) * m_s_per_unit
        except LinkError as exc:
            self.recorder.event("speed_limit", name=link.name, param=name, error=str(exc))
            return
        self.recorder.event(
            "speed_limit", name=link.name, param=name, value_m_s=now_m_s, wanted_m_s=wanted_m_s
        )
        if now_m_s < wanted_m_s - 1e-3:
            self._note(f"{link.name}: {name} stays at {now_m_s:g} m/s (< {wanted_m_s:g} wanted)")

    # --- link supervision ---
    def _supervise(self) -> None:
        """Mark lost vehicles, start rejoining returned ones, finish rejoins at altitude."""
        for v in self.vehicles:
            state = v.link.state()
            lost = v.link.is_lost(self.config.lost_timeout_s)
            rebooted = state.reboot_count != v.reboot_count
            if v.status is not LinkStatus.LOST and lost:
                v.status = LinkStatus.LOST
                self.lost_events += 1
                self.recorder.event("lost", vehicle=v.index, name=v.link.name, xyz_m=v.last_xyz_m)
                self._note(f"vehicle {v.index} ({v.link.name}) LOST")
                continue
            if (v.status is LinkStatus.LOST and not lost) or (rebooted and not lost):
                v.reboot_count = state.reboot_count
                self._rejoin(v)
            elif v.status is LinkStatus.REJOINING:
                xyz = self._reported_xyz(v)
                if abs(xyz[2] - v.rejoin_target_height_m) <= REJOIN_HEIGHT_TOLERANCE_M:
                    v.status = LinkStatus.OK
                    self.recorder.event("rejoined", vehicle=v.index, xyz_m=xyz)
                    self._note(f"vehicle {v.index} back in the formation")

    def _rejoin(self, v: _Vehicle) -> None:
        assert self.streamer is not None
        self.recorder.event("returned", vehicle=v.index, name=v.link.name)
        self._note(f"vehicle {v.index} answers again; rejoining")
        try:
            v.frame = self._setup_link(v.link)
            home_height_m = v.frame.origin_xyz_m[2]
            plan = start_take_off(
                v.link, self.streamer, self.altitude_m - home_height_m, flavour=self.config.flavour
            )
            v.status = LinkStatus.REJOINING
            v.rejoin_target_height_m = self.altitude_m
            v.last_xyz_m = self._reported_xyz(v)
            if not plan.launched:  # already flying: hold where it is at the working altitude
                x, y, _ = v.last_xyz_m
                self._send(v, (x, y, self.altitude_m))
        except (TimeoutError, RuntimeError) as exc:
            # stays lost-like; retried when it is lost and comes back again, or next reboot
            v.status = LinkStatus.LOST
            self.recorder.event("rejoin_failed", vehicle=v.index, error=str(exc))
            self._note(f"vehicle {v.index}: rejoin failed: {exc}")

    def _tick(self) -> float:
        """One control-loop tick: supervise links, advance the vehicle clock, refresh the view."""
        self._supervise()
        states = [v.link.state() for v in self.vehicles]
        alive = [v.status is not LinkStatus.LOST for v in self.vehicles]
        elapsed = self.clock.update([s.time_boot_ms for s in states], alive)
        if time.monotonic() - self.clock.last_advance_monotonic_s > STALL_TIMEOUT_S:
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

    def _position_errors_m(self) -> list[float]:
        out = []
        for v in self.vehicles:
            cmd = v.commanded_xyz_m
            xyz = self._reported_xyz(v)
            out.append(math.nan if cmd is None else math.dist(cmd, xyz))
        return out

    def _refresh_view(self, sum_rate_bps: float | None) -> None:
        if self._bar is None:
            return
        errors = self._position_errors_m()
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
            with _stop_on_sigterm():
                self.fleet = FleetLink(
                    self.specs, signing=signing, tlog_path=self.recorder.out_dir / TLOG
                )
                self.streamer = SetpointStreamer(rate_hz=cfg.setpoint_rate_hz)
                self.fleet.wait_heartbeats(cfg.heartbeat_timeout_s)
                for j, link in enumerate(self.fleet.vehicles):
                    frame = self._setup_link(link)
                    self.vehicles.append(_Vehicle(j, link, frame, reboot_count=0))
                    self.recorder.event(
                        "connected", vehicle=j, name=link.name, home_xyz_m=frame.origin_xyz_m
                    )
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
            if self.fleet is not None:
                self.fleet.close()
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
        assert self.streamer is not None
        plans = []
        for v in self.vehicles:
            home_height_m = v.frame.origin_xyz_m[2]
            plan = start_take_off(
                v.link, self.streamer, self.altitude_m - home_height_m, flavour=self.config.flavour
            )
            plans.append(plan)
            self.recorder.event(
                "take_off", vehicle=v.index, flavour=str(plan.flavour), launched=plan.launched
            )
        launched = [p for p in plans if p.launched]
        if launched:
            self._note(f"taking off {len(launched)} vehicle(s) to {self.altitude_m:.0f} m")
            wait_take_off(
                launched,
                self.streamer,
                timeout_s=self.config.takeoff_timeout_s,
                tolerance_m=TAKEOFF_TOLERANCE_M,
            )

    def _transit(self, initial_xy_m: np.ndarray) -> None:
        """Fly every vehicle to the initial positions at the scenario altitude (clamped carrot)."""
        goals = [(float(x), float(y), self.altitude_m) for x, y in initial_xy_m]
        self._note("flying to the initial positions")
        deadline = time.monotonic() + self.config.transit_timeout_s
        while True:
            self._tick()
            arrived = True
            for v, goal in zip(self.vehicles, goals, strict=True):
                if v.status is LinkStatus.LOST:
                    continue
                current = self._reported_xyz(v)
                setpoint = clamp_setpoint(
                    goal,
                    current,
                    area=self.area,
                    height_band_m=self.band_m,
                    max_step_m=TRANSIT_LEAD_M,
                )
                self._send(v, setpoint.xyz_m)
                if math.dist(goal, current) > ARRIVAL_TOLERANCE_M:
                    arrived = False
            self._refresh_view(None)
            if self._bar is not None:
                self._bar.refresh()
            if arrived:
                return
            if time.monotonic() > deadline:
                raise RunAbortedError(
                    f"vehicles did not reach the initial positions within "
                    f"{self.config.transit_timeout_s:.0f} s: errors "
                    + ", ".join(f"{e:.1f}" for e in self._position_errors_m())
                    + " m"
                )
            time.sleep(TICK_S * 5)

    def _fly_instants(self) -> None:
        from uavctl.netmodel import evaluate, fading_gains
        from uavctl.netmodel.reward import sequential_rewards

        assert self.streamer is not None
        instant_ms = self.scenario.instant_s * MS_PER_S
        start_ms = self._tick()
        self.planner.reset(np.array([self._reported_xyz(v)[:2] for v in self.vehicles]))
        wall0 = time.monotonic()
        last_sum: float | None = None
        learn_prev: dict[str, Any] | None = None
        for t in range(self.n_instants):
            t_start_ms = start_ms + t * instant_ms
            start_xyz = np.array([self._reported_xyz(v) for v in self.vehicles])
            ue = self.ue_xy_m[t]
            statuses = [v.status for v in self.vehicles]
            if self.learner is not None:
                learn_obs, learn_ok = self._learn_observe(t, start_xyz, statuses)
                self._learn_step(t, learn_prev, learn_obs, learn_ok)
                self.planner.bundle.weights = self.learner.weights()  # act with the latest
            planned = np.asarray(self.planner.plan(ue, start_xyz[:, :2].copy(), t), dtype=float)
            if self.learner is not None:
                planned = self._learn_act(start_xyz[:, :2], planned)
            actions = getattr(self.planner, "last_actions", None)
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
                self._send(v, setpoint.xyz_m)
            end_ms = self._wait_vehicle_time(
                t_start_ms + instant_ms, lambda s=last_sum: self._refresh_view(s)
            )
            end_xyz = np.array([self._reported_xyz(v) for v in self.vehicles])
            # network model on the REPORTED positions (3-D: the real heights count)
            h = fading_gains(self.fading_seed, t, len(ue), self.n_bs, self.scenario.fading)
            snap = evaluate(self.network, ue, end_xyz, h)
            rewards, _stages = sequential_rewards(self.network, ue, start_xyz, end_xyz, h)
            ues_per_bs = snap.ues_per_bs(self.n_bs)
            values: dict[str, Any] = {
                "instant": t,
                "vehicle_time_start_s": t_start_ms / MS_PER_S,
                "vehicle_time_end_s": end_ms / MS_PER_S,
                "wall_time_s": time.monotonic() - wall0,
                "sum_rate_bps": snap.sum_rate_bps,
            }
            for v in self.vehicles:
                j = v.index
                p = f"uav{j}_"
                rate = self.streamer.achieved_rate_hz(v.link)
                error = float(np.linalg.norm(end_xyz[j] - commanded[j]))
                for a, axis in enumerate("xyz"):
                    values[p + f"start_{axis}_m"] = float(start_xyz[j, a])
                    values[p + f"{axis}_m"] = float(end_xyz[j, a])
                    values[p + f"cmd_{axis}_m"] = float(commanded[j, a])
                values[p + "plan_x_m"] = float(planned[j, 0])
                values[p + "plan_y_m"] = float(planned[j, 1])
                values[p + "error_m"] = error
                values[p + "action"] = "" if actions is None else int(np.asarray(actions)[j])
                values[p + "reward"] = float(rewards[j])
                values[p + "link"] = statuses[j].value
                values[p + "setpoint_rate_hz"] = rate
                if statuses[j] is LinkStatus.OK:
                    self.rates_hz[j].append(rate)
                    self.errors_m[j].append(error)
            for k in range(self.n_bs):
                values[f"bs{k}_ues"] = int(ues_per_bs[k])
            self.recorder.write_instant(row_dict(self.recorder.columns, values), ue)
            self.instants_completed = t + 1
            if self.learner is not None:
                learn_prev = {
                    "obs": learn_obs,
                    "actions": np.asarray(actions, dtype=np.int64).copy(),
                    "rewards": np.asarray(rewards, dtype=np.float64).copy(),
                    "ok": learn_ok,
                    "explored": self.learner.last_explored.copy(),
                }
            self.sum_rates_bps.append(snap.sum_rate_bps)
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
                    hold(v.link, flavour=self.config.flavour)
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
            "setpoint_rate_hz": [stats(r) for r in self.rates_hz],
            "position_error_m": [stats(e) for e in self.errors_m],
            "lost_events": self.lost_events,
            **({"learning": self.learner.stats()} if self.learner is not None else {}),
        }


@contextmanager
def _stop_on_sigterm() -> Iterator[None]:
    """Turn SIGTERM into StopRequested in the main thread (Ctrl-C already raises)."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, _frame: Any) -> None:
        raise StopRequested(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_controller(config: RunConfig) -> RunResult:
    return Controller(config).run()
