"""The run token: control of a trial belongs to the run that started it.

A run (one ``Session``: the simulator plus its schema nodes, in one process or many) makes
a fresh random token. The token itself never goes on the wire: the run's own messages
carry ``auth``, an HMAC-SHA256 of their content keyed with it, so a process that only
listens on the domain (``ros2 topic echo``) can read them but cannot forge or alter one.

- ``/sim/trial`` and ``/sim/trial_ack``: JSON with an ``"auth"`` field over the other fields.
- ``cmd_vel`` (geometry_msgs/TwistStamped): ``header.frame_id`` is ``<frame>#<auth>`` where
  ``<auth>`` covers the topic, the stamp, the six twist values and ``<frame>`` (the
  actuator's ``frame_id`` parameter, usually empty).

Child processes of a run get the token in the environment (:data:`ENV`), never on a
command line (which every user of the machine can read). Stdlib only: the simulator and
the schema framework both use it.
"""
from __future__ import annotations

import hashlib
import hmac
import json
import os
import secrets
from typing import Optional

ENV = "SCHEMA_NODES_RUN_TOKEN"
_AUTH_HEX = 32          # 128 bits of the MAC: plenty against guessing, short on the wire


class RunToken:
    """A run's secret; signs and checks the run's trial, ack and command messages."""

    __slots__ = ("_key",)

    def __init__(self, token: str):
        if not isinstance(token, str) or len(token) < 16:
            raise ValueError("a run token is a string of at least 16 characters")
        self._key = token.encode()

    @classmethod
    def new(cls) -> "RunToken":
        """A fresh token (one per run)."""
        return cls(secrets.token_hex(16))

    @classmethod
    def from_env(cls, env=None) -> Optional["RunToken"]:
        """The token a parent run handed down in :data:`ENV`, or None."""
        value = (os.environ if env is None else env).get(ENV)
        return cls(value) if value else None

    def env(self) -> dict:
        """``{ENV: token}``: what a child process of the run needs."""
        return {ENV: self._key.decode()}

    def __repr__(self):
        return "RunToken(<hidden>)"      # never printed into a log

    # ------------------------------------------------------------------ JSON messages
    def _mac(self, text: str) -> str:
        return hmac.new(self._key, text.encode(), hashlib.sha256).hexdigest()[:_AUTH_HEX]

    @staticmethod
    def _canonical(data: dict) -> str:
        return json.dumps({k: v for k, v in data.items() if k != "auth"}, sort_keys=True,
                          separators=(",", ":"), allow_nan=False)

    def sign(self, data: dict) -> dict:
        """``data`` plus ``"auth"`` (a copy; ``data`` is JSON-able)."""
        signed = dict(data)
        signed["auth"] = self._mac(self._canonical(data))
        return signed

    def verify(self, data) -> Optional[str]:
        """None if ``data`` (a decoded JSON message) carries this run's ``auth``, else why not."""
        if not isinstance(data, dict):
            return "not a JSON object"
        auth = data.get("auth")
        if not isinstance(auth, str):
            return "no run token (field 'auth')"
        try:
            expected = self._mac(self._canonical(data))
        except (TypeError, ValueError) as err:
            return f"unsigned content ({err})"
        if not hmac.compare_digest(auth, expected):
            return "token of another run"
        return None

    # ------------------------------------------------------------------ wheel commands
    def _twist_mac(self, topic: str, msg, frame: str) -> str:
        s, t = msg.header.stamp, msg.twist
        text = (f"{topic}|{s.sec}|{s.nanosec}|{frame}|{t.linear.x!r}|{t.linear.y!r}|{t.linear.z!r}|"
                f"{t.angular.x!r}|{t.angular.y!r}|{t.angular.z!r}")
        return self._mac(text)

    def sign_command(self, topic: str, msg) -> None:
        """Stamp a TwistStamped ``msg`` for ``topic`` (absolute name) as this run's, in place.
        Messages without a header and a twist are left as they are."""
        header, twist = getattr(msg, "header", None), getattr(msg, "twist", None)
        if header is None or twist is None or not hasattr(twist, "linear"):
            return
        frame = header.frame_id
        header.frame_id = f"{frame}#{self._twist_mac(topic, msg, frame)}"

    def verify_command(self, topic: str, msg) -> Optional[str]:
        """None if TwistStamped ``msg`` on ``topic`` was signed by this run, else why not."""
        frame, sep, auth = msg.header.frame_id.rpartition("#")
        if not sep:
            return "no run token in header.frame_id"
        try:
            expected = self._twist_mac(topic, msg, frame)
        except (TypeError, ValueError) as err:
            return f"unsigned content ({err})"
        if not hmac.compare_digest(auth, expected):
            return "token of another run, or altered"
        return None


def base_frame(frame_id: str) -> str:
    """The frame of a signed command's ``header.frame_id`` (the part before ``#``)."""
    return frame_id.rpartition("#")[0] if "#" in frame_id else frame_id


class TrialGate:
    """What a schema node of a run accepts as a new trial: signed by the run and newer than
    the trial it is in (start ticks only grow within a simulator's life), so neither a
    stranger's ``/sim/trial`` nor a replay of an earlier one resets it. Without a token
    (a node nobody owns, e.g. under a test's stand-in simulator) every trial passes."""

    def __init__(self, token: Optional[RunToken]):
        self.token = token
        self.start_tick: Optional[int] = None

    def refuse(self, trial: dict) -> Optional[str]:
        """None to accept ``trial`` (a decoded /sim/trial), else the reason to refuse it."""
        if self.token is None:
            return None
        why = self.token.verify(trial)
        if why is not None:
            return why
        start = trial.get("start_tick")
        if self.start_tick is not None and start < self.start_tick:
            return f"an earlier trial (start tick {start} < {self.start_tick})"
        return None

    def accepted(self, trial: dict) -> None:
        """Note the trial now in force."""
        self.start_tick = trial.get("start_tick")

    def ack(self, trial, node: str) -> str:
        """The ``/sim/trial_ack`` JSON for ``trial`` from ``node`` (signed if we have a token)."""
        return self._text({"trial": trial, "node": node})

    def progress(self, trial, node: str, ready: int, waiting: str) -> str:
        """The ``/sim/trial_ack`` progress note of ``node`` for ``trial``, not yet acked:
        ``ready`` start conditions hold, ``waiting`` in words (signed if we have a token)."""
        from . import codec
        return self._text(codec.trial_progress(trial, node, ready, waiting))

    def _text(self, data: dict) -> str:
        if self.token is None:
            from . import codec
            return codec.dumps(data)
        return json.dumps(self.token.sign(data), separators=(",", ":"))
