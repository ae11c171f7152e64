"""What a bundle sees at each instant of one run, in one place: the `dqn` planner (flights,
evaluation, replay, the controller) and learning from recorded runs (`uavctl.train.from_runs`)
both observe through `BundleObserver`, so a transition is encoded as it was flown.

It applies, in this order: the bundle's UE forecast (`uavctl.policy.ue_forecast`), the UEs'
history for motion-aware encodings (`UEHistory`), the move gains on the present UEs where the
forecast says `move_gains_on = "present"` (or, with `guard_on = "present"`, the action filter's
gains apart: `choose`), and a budgeted action filter's rows without the gains where the moves
are not scored (`uavctl.policy.action_filter`). A bundle's route prior
(`uavctl.policy.route_prior`) checks the present UEs against its schedule in `observe` and puts
the route's moves in `choose`, judged on the move gains on the present UEs; once it is off,
its `off_route_max_loss_pct` (where set) narrows the action filter.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uavctl.policy.bundle import PolicyBundle
from uavctl.policy.observation import ObservationSpec, UEHistory


class BundleObserver:
    """`observe(uav, ue, instant)` → the (M, obs_dim) float32 rows the bundle acts on. `spec`
    is the bundle's encoding bound to the scenario flown (`PolicyBundle.observation_for`);
    `reset()` starts a new run (no motion or forecast history). `act` is one whole decision,
    as the `dqn` planner takes it:

        observer = BundleObserver.for_scenario(bundle, scenario)
        actions = observer.act(uav_xy_m, ue_xy_m, instant)   # (M,), instant by instant
    """

    def __init__(self, bundle: PolicyBundle, spec: ObservationSpec) -> None:
        self.bundle = bundle
        self.spec = spec
        self._history = UEHistory(spec.past_instants)
        forecast = bundle.ue_forecast
        area = (spec.width_m, spec.height_m)
        self._forecaster = forecast.forecaster(area) if forecast is not None else None
        # with move_gains_on = "present" the rest is encoded on the forecast without the gains
        gains_now = forecast is not None and forecast.move_gains_on == "present"
        self._gainless_spec = spec.without_move_gains() if gains_now else None
        # guard_on = "present" apart from the network's forecast gains: scored once more
        self._guard_now = (
            forecast is not None
            and bundle.action_filter is not None
            and forecast.move_gains_on == "forecast"
            and forecast.guard_gains_on == "present"
        )
        # the filter's gains of the last `observe` where they are not the observation's
        self.guard_gains: NDArray[np.float32] | None = None
        # a budgeted filter: where the moves are not scored, the encoding without the gains
        f = self._filter = bundle.action_filter
        self._budgeted = f if f is not None and f.max_scored_links is not None else None
        self._unscored_spec = spec.without_move_gains() if self._budgeted else None
        prior = bundle.route_prior
        self.route = None if prior is None else prior.follower(area, bundle.step_m)
        # the filter once the route is off, narrowed to the prior's `off_route_max_loss_pct`
        off_pct = None if prior is None else prior.off_route_max_loss_pct
        self._off_route_filter = (
            None if f is None or off_pct is None else dataclasses.replace(f, max_loss_pct=off_pct)
        )
        # the move gains on the present UEs that judge the route's moves (last `observe`)
        self.route_gains: NDArray[np.float32] | None = None

    @classmethod
    def for_scenario(cls, bundle: PolicyBundle, scenario: object) -> BundleObserver:
        """The observer of `bundle` on `scenario` (a `uavctl.scenario.Scenario`)."""
        return cls(bundle, bundle.observation_for(scenario))

    def act(self, uav_xy_m: ArrayLike, ue_xy_m: ArrayLike, instant: int) -> NDArray[np.int64]:
        """One decision of a run: `observe`, the bundle's Q-values, `choose`. Call it at every
        instant in order (the forecast, the motion history and the route prior keep state);
        `moves[a] * step_m` is each UAV's displacement."""
        obs = self.observe(uav_xy_m, ue_xy_m, instant)
        return self.choose(self.bundle.q_values(obs), obs)

    def reset(self) -> None:
        self._history = UEHistory(self.spec.past_instants)
        if self._forecaster is not None:
            self._forecaster.reset()
        if self.route is not None:
            self.route.reset()

    def observe(self, uav_xy_m: ArrayLike, ue_xy_m: ArrayLike, instant: int) -> NDArray[np.float32]:
        uav = np.asarray(uav_xy_m, dtype=np.float64)[:, :2]
        present = np.asarray(ue_xy_m, dtype=np.float64)
        self.guard_gains = self.route_gains = None
        rows, gains_now = self._encode(uav, present, instant)
        if self.route is not None:
            self.route.observe(uav, present, instant)
            # the present gains: the rows' own, else the guard's, else scored once more here
            if self.route.on and gains_now:
                self.route_gains = rows[:, -5:]
            elif self.route.on:
                self.route_gains = self.guard_gains
                if self.route_gains is None:
                    self.route_gains = self.spec.move_gains(uav, present).astype(np.float32)
        return rows

    def _encode(
        self, uav: NDArray[np.float64], present: NDArray[np.float64], instant: int
    ) -> tuple[NDArray[np.float32], bool]:
        """The rows, and whether their last five values are the move gains on the present UEs."""
        seen = present if self._forecaster is None else self._forecaster.seen(instant, present)
        if (
            self._budgeted is not None
            and self._unscored_spec is not None
            and not self._budgeted.scores(len(uav), len(seen))
        ):
            # over the filter's budget: the network's own inputs, the gains left 0, so that
            # every move is allowed and the greedy move is the network's (it does not read them)
            rows = self._history.encode(self._unscored_spec, uav, seen, instant)
            gains = np.zeros((len(rows), self.spec.obs_dim - rows.shape[1]), np.float32)
            return np.concatenate([rows, gains], axis=1), False
        if self._gainless_spec is not None:
            rows = self._history.encode(self._gainless_spec, uav, seen, instant)
            now = self.spec.move_gains(uav, present).astype(np.float32)
            return np.concatenate([rows, now], axis=1), True
        if self._guard_now:
            self.guard_gains = self.spec.move_gains(uav, present).astype(np.float32)
        return self._history.encode(self.spec, uav, seen, instant), self._forecaster is None

    def choose(self, q_values: NDArray[np.float32], obs: NDArray[np.float32]) -> NDArray[np.int64]:
        """The bundle's actions on these Q-values of the last `observe`: greedy, within its
        action filter on the observation's gains or on `guard_gains` where they are apart (the
        narrower off-route filter once the route prior is off, where it has one); then the route
        prior's moves where it is on and allows them."""
        f = self._filter
        if self._off_route_filter is not None and self.route is not None and self.route.off:
            f = self._off_route_filter
        if f is None:
            actions = np.argmax(q_values, axis=1).astype(np.int64)
        elif self.guard_gains is not None:
            actions = f.choose_by_gains(q_values, self.guard_gains)
        else:
            actions = f.choose(q_values, obs)
        if self.route is None or self.route_gains is None:
            return actions
        return self.route.choose(actions, self.route_gains)
