"""Who may control a trial: the run that started it (docs/interfaces.md, "Run token").

:class:`ControlGuard` is the simulator's gatekeeper. With a run token (a simulator a run
owns) it refuses - logs, rate-limited, and counts - resets through the service, acks and
``/sim/trial`` messages not signed by the run, and wheel commands not signed by the run's
actuator. Optionally (``teleop``, fixed when the simulator is made) a teleoperator's
``/<robot>/cmd_vel_teleop`` (geometry_msgs/Twist) takes priority over the controller, as
in twist_mux, for ``hold_ticks`` ticks after each message. Everything that came from
outside during a trial is in :meth:`summary` (the run summary's ``interference``).
"""
from __future__ import annotations

import math
import time

REFUSED_KINDS = ("reset", "trial", "trial_ack", "cmd_vel", "cmd_vel_teleop")


class ControlGuard:
    """Gatekeeper of one simulator; ``token`` None = nobody owns it (everything passes,
    as for a bare simulator driven by a user's own controller)."""

    def __init__(self, token, logger, throttle: float, teleop: bool = False, hold_ticks: int = 8):
        self.token = token
        self.teleop = bool(teleop)
        self.hold_ticks = int(hold_ticks)
        self._logger = logger
        self._throttle = throttle
        self._last_log, self._skipped = {}, {}
        self.new_trial()

    def new_trial(self) -> None:
        """Counters of the trial that starts now."""
        self.refused = {kind: 0 for kind in REFUSED_KINDS}
        self.teleop_ticks = {}
        self._teleop = {}           # robot -> (linear, angular, tick it arrived)

    # ------------------------------------------------------------------ refusals
    def refuse(self, kind: str, detail: str) -> None:
        """Count and log one refused input: one line per kind per ``throttle`` wall seconds
        (a flood of one kind neither floods the log nor hides another kind)."""
        self.refused[kind] += 1
        now = time.monotonic()
        if now - self._last_log.get(kind, -math.inf) < self._throttle:
            self._skipped[kind] = self._skipped.get(kind, 0) + 1
            return
        skipped = self._skipped.pop(kind, 0)
        self._last_log[kind] = now
        self._logger.warning(f"refused: {detail}" + (f" ({skipped} more refused since the last line)" if skipped else ""))

    def json_ok(self, kind: str, topic: str, data) -> bool:
        """Whether a decoded ``/sim/trial`` or ``/sim/trial_ack`` message is the run's own."""
        if self.token is None:
            return True
        why = self.token.verify(data)
        if why is None:
            return True
        self.refuse(kind, f"{topic} message not from this run ({why})")
        return False

    def command_ok(self, robot: str, topic: str, msg) -> bool:
        """Whether a cmd_vel came from the run's actuator of ``robot``."""
        if self.token is None:
            return True
        why = self.token.verify_command(topic, msg)
        if why is None:
            return True
        self.refuse("cmd_vel", f"{topic} not from this run's actuator ({why}); "
                               f"a teleoperator uses /{robot}/cmd_vel_teleop (simulator started with teleop)")
        return False

    def reset_refusal(self) -> str | None:
        """Why a reset through the service is refused (None: allowed)."""
        if self.token is None:
            return None
        why = ("this simulator belongs to a run, which starts its trials itself; "
               "std_srvs/Trigger cannot carry the run's token")
        self.refuse("reset", f"/khepera_sim/reset: {why}")
        return why

    # ------------------------------------------------------------------ teleop
    def on_teleop(self, robot: str, msg, tick: int) -> None:
        """A Twist on ``/<robot>/cmd_vel_teleop``: held for the next ``hold_ticks`` commands."""
        topic = f"/{robot}/cmd_vel_teleop"
        if not self.teleop:
            self.refuse("cmd_vel_teleop", f"{topic}: teleop is not enabled for this run "
                                          "(bringup.py --teleop)")
            return
        v, w = msg.linear.x, msg.angular.z
        if not (math.isfinite(v) and math.isfinite(w)):
            self.refuse("cmd_vel_teleop", f"{topic}: not finite (linear {v}, angular {w})")
            return
        self._teleop[robot] = (float(v), float(w), tick)

    def override(self, commands: dict, tick: int) -> dict:
        """The commands of ``tick`` with a recent teleop command in place of the controller's."""
        if not self._teleop:
            return commands
        out = dict(commands)
        for robot, (v, w, since) in list(self._teleop.items()):
            if tick - since >= self.hold_ticks:
                del self._teleop[robot]           # released: the controller has the wheels again
                self._logger.info(f"teleop released {robot} at tick {tick}")
                continue
            if robot in out:
                if robot not in self.teleop_ticks:
                    self._logger.warning(f"teleop in control of {robot} from tick {tick}")
                out[robot] = (v, w)
                self.teleop_ticks[robot] = self.teleop_ticks.get(robot, 0) + 1
        return out

    # ------------------------------------------------------------------ results
    def summary(self) -> dict:
        """``{"refused": {kind: count}, "teleop_ticks": {robot: ticks}}`` of this trial."""
        return {"refused": dict(self.refused), "teleop_ticks": dict(self.teleop_ticks)}

    def disturbed(self) -> bool:
        """Whether anything from outside the run reached this trial (refused or honoured)."""
        return any(self.refused.values()) or any(self.teleop_ticks.values())
