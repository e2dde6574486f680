"""The flight controller, chosen by QS_CTRL and switchable in flight.

0 = the cascaded PID (#3), 1 = the predictive-PID paper's composite on altitude/roll/pitch/yaw
under the same position loop, 2 = the NMPC chapter's NMPC with the cascaded PID as its ground phase
and watchdog fallback. All share the node's CascadedPid (its position loop, integrators and
mixer state), so a switch hands over from the last outputs: the composite starts from the
torque and thrust the previous controller commanded (``bumpless_init``), the NMPC from the
rotor thrusts the PID allocated last, and the PID from its own, still-running position loop.
Controllers are built on first selection (the NMPC's solver takes ~0.1 s to build).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from quadsitl.paramspec import param

from . import CONTROLLER_NAMES
from .cascade import CascadedPid, TrajectorySetpoint, VehicleState
from .composite import BRANCH_NAMES, CompositeCascade, CompositeParams
from .dmc import DmcParams
from .nmpc import ACTIVE_NMPC, NmpcCascade, NmpcParams

CHANNELS = ("z", "roll", "pitch", "yaw")    # the composite's channels, in its branch order


@dataclass(frozen=True)
class ControllerSelectParams:
    ctrl: int = param("QS_CTRL", 0, 0, 2, "",
                      "flight controller: 0 cascaded PID, 1 composite predictive-PID, 2 NMPC",
                      is_int=True)


@dataclass(frozen=True)
class ControllerReport:
    """What a ground station and the log are told about the controller in charge."""
    selected: str                  # QS_CTRL's controller
    flying: str                    # who made this sample's motor commands (NMPC may hand to PID)
    branches: str                  # composite: "z=mpc roll=pid …"; "" otherwise
    branch_codes: tuple            # composite: BRANCH_* per channel; () otherwise
    solve_time_s: float            # NMPC: last solve; NaN otherwise
    thrust_sp_n: float             # collective thrust behind the motor commands


class ControllerRegistry:
    def __init__(self, cascade: CascadedPid, clock=None):
        """``clock``: the NMPC watchdog's wall clock (autopilot.control.nmpc), its owner's."""
        self.cascade = cascade
        self._clock = clock
        self.selected = "pid"
        self._built: dict[str, object] = {"pid": cascade}
        self._composite_params = CompositeParams()
        self._dmc_params = DmcParams()
        self._nmpc_params = NmpcParams()
        self.report: ControllerReport | None = None
        self.status = None
        self._pid_flew = False
        self.stood_down = ""     # why the selected model-based controller does not fly

    @property
    def pid_flies(self) -> bool:
        """The cascaded PID makes the motor commands: selected, or in place of a model-based
        controller that stood down."""
        return self.selected == "pid" or bool(self.stood_down)

    def stand_down(self, reason: str) -> str | None:
        """The model-based controllers' models (the configured airframe's mass, inertia and
        rotors) do not fit the vehicle: the PID flies until a restart. A STATUSTEXT line
        (≤ 50 characters) the first time, if one of them was selected."""
        if self.stood_down:
            return None
        self.stood_down = reason
        if self.selected == "pid":
            return None
        return f"{self.selected.upper()} off, PID flies: {reason}"[:50]

    @property
    def active(self):
        return self._built[self.selected]

    def set_params(self, composite: CompositeParams, dmc: DmcParams, nmpc: NmpcParams) -> None:
        self._composite_params, self._dmc_params, self._nmpc_params = composite, dmc, nmpc
        c = self._built.get("composite")
        if c is not None:
            c.params, c.dmc_params = composite, dmc
        n = self._built.get("nmpc")
        if n is not None and n.params != nmpc:
            n.params = nmpc

    def select(self, index: int, state: VehicleState | None) -> str | None:
        """Make QS_CTRL's controller the one flying; a STATUSTEXT line if it changed."""
        name = CONTROLLER_NAMES[index]
        if name == self.selected:
            return None
        ctrl = self._built.get(name) or self._build(name)
        self._hand_over(ctrl, state)
        self.selected = name
        return f"Controller: {name}"

    def _hand_over(self, ctrl, state: VehicleState | None) -> None:
        """``ctrl`` continues from the outputs in ``self.status`` (another controller's)."""
        last = self.status
        if last is None or state is None:
            return
        if isinstance(ctrl, CompositeCascade):
            torque, thrust = _last_outputs(last)
            ctrl.bumpless_init(torque, thrust, state.q_wxyz)
        elif isinstance(ctrl, NmpcCascade):
            mixer = getattr(last, "mixer", None)
            if mixer is not None:
                ctrl.take_over(mixer.rotor_thrust_n)

    def _build(self, name: str):
        if name == "composite":
            ctrl = CompositeCascade(self.cascade.airframe, self._composite_params,
                                    self._dmc_params, position_control=self.cascade.position)
        else:
            ctrl = NmpcCascade(self.cascade.airframe, self._nmpc_params, fallback=self.cascade,
                               clock=self._clock)
        self._built[name] = ctrl
        return ctrl

    def flies(self, override) -> bool:
        """The selected (non-PID) controller flies this offboard attitude target itself; if
        not, the cascade's attitude stage does (the NMPC: its model tracks states, and a
        target with a fixed thrust is not one)."""
        return self.selected == "composite" and self.active.flies(override)

    def update(self, state: VehicleState, setpoint: TrajectorySetpoint, dt_s: float,
               landed: bool, armed: bool, override=None):
        """The non-PID controllers' whole update (position loop included, unless an attitude
        target it flies replaces it) for one sample."""
        if self._pid_flew:
            self._hand_over(self.active, state)
            self._pid_flew = False
        if override is None:
            st = self.active.update(state, setpoint, dt_s, landed=landed, armed=armed)
        else:
            st = self.active.update(state, setpoint, dt_s, landed=landed, armed=armed,
                                    override=override)
        self.status = st
        self.report = self._report(st)
        return st

    def note_pid(self, st) -> None:
        """The cascaded PID flew this sample (its split update ran in the node): as the
        selected controller, or in place of one that does not fly an offboard attitude target
        (``flies``; then the report says so: selected X, flying pid)."""
        self.status = st
        self._pid_flew = self.selected != "pid"     # the selected one takes over from this
        self.report = ControllerReport(self.selected, "pid", "", (), math.nan, st.thrust_sp_n)

    def take_events(self) -> list[str]:
        n = self._built.get("nmpc")
        return n.take_events() if n is not None else []

    def reset(self) -> None:
        for ctrl in self._built.values():
            if ctrl is not self.cascade:
                ctrl.reset()
        self.status = self.report = None
        self._pid_flew = False
        self.stood_down = ""

    def _report(self, st) -> ControllerReport:
        nan = math.nan
        if self.selected == "composite":
            codes = tuple(st.branches)
            text = " ".join(f"{c}={BRANCH_NAMES[b]}" for c, b in zip(CHANNELS, codes))
            return ControllerReport("composite", "composite", text, codes, nan, st.thrust_sp_n)
        if self.selected == "nmpc":
            flying = "nmpc" if st.active == ACTIVE_NMPC else "pid"
            return ControllerReport("nmpc", flying, "", (), st.solve_time_s, st.thrust_sp_n)
        return ControllerReport("pid", "pid", "", (), nan, st.thrust_sp_n)


def _last_outputs(st) -> tuple[tuple, float]:
    """(torque N·m FRD, collective thrust N) of any controller's status (CONTROLLER_FIELDS);
    no torque (the NMPC flying itself): none carried over."""
    torque = st.torque_sp_frd_nm
    if not all(math.isfinite(v) for v in torque):
        torque = (0.0, 0.0, 0.0)
    return torque, st.thrust_sp_n
