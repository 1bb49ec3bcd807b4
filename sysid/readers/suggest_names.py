"""Signal-group candidates from field names, for `sysid.readers.suggest`.

A name with an axis letter at a word's end (``px``, ``imu_acc_x``, ``pose.orientation.w``,
``pos_e_mm``), an index at its end (``q[0]``, ``esc1``) or an angle (``roll``, ``att_yaw``) is
a member of the group its other characters name; a group with all the axes of a vector,
quaternion or Euler set is a candidate.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

AXIS_LETTERS = "xyzwenud"
SETPOINT_WORDS = ("setpoint", "target", "desired", "command", "demand", "controller", "goal")
SETPOINT_TOKENS = {"sp", "ref", "des", "cmd", "pid", "ctrl", "out", "output", "u", "thrust"}
ESTIMATE_WORDS = ("estimate", "estimator", "filtered", "ekf")
ESTIMATE_TOKENS = {"est", "kf", "fused"}
ROLE_TOKENS = (
    ("body_rates", {"gyro", "gyr", "omega", "rate", "rates", "w", "ang", "angular"}),
    ("specific_force", {"acc", "accel", "accelerometer", "acceleration", "specific", "sf", "a"}),
    ("velocity", {"v", "vel", "velocity", "speed", "twist", "linear"}),
    ("position", {"p", "pos", "position", "pose", "loc", "location"}),
)
NEUTRAL_TOKENS = {"imu", "vicon", "mocap", "mm", "cm", "m", "s", "s2", "deg", "rad", "xyz"}
TIME_NAMES = ("t", "time", "timestamp", "stamp", "time_s", "t_s")
TIME_UNIT_WORDS = {"s": "s", "sec": "s", "ms": "ms", "msec": "ms", "us": "us", "usec": "us",
                   "ns": "ns", "nsec": "ns"}  # fmt: skip

MOTOR_TOKENS = {"m", "motor", "motors", "esc", "pwm", "rc", "rcou", "out", "output", "outputs",
                "channels", "control", "actuator", "c", "servo", "thr"}  # fmt: skip
BATTERY_TOKENS = {"vbat", "battery", "bat", "batt", "volt", "voltage", "voltage_v"}


@dataclass
class Candidate:
    """Fields of one stream that may form a signal group, in the group's order."""

    stream: str
    fields: tuple[str, ...]
    key: str  # the name pattern, e.g. ``q{}`` or ``esc#``
    kind: str  # vector | quaternion | quaternion_indexed | euler | indexed
    world: str = ""  # enu | ned where the axis names say
    order: int = 0  # position in the log

    @property
    def tokens(self) -> list[str]:
        text = re.sub(r"([a-z])([A-Z])", r"\1_\2", self.key.replace("{}", "").replace("#", ""))
        return [t for t in re.split(r"[^A-Za-z0-9]+", text.lower()) if t]

    @property
    def name_class(self) -> int:
        """0 a measurement, 1 an estimate, 2 a setpoint or controller output (from the name)."""
        low, tokens = self.key.lower(), set(self.tokens)
        if tokens & SETPOINT_TOKENS or any(w in low for w in SETPOINT_WORDS):
            return 2
        if tokens & ESTIMATE_TOKENS or any(w in low for w in ESTIMATE_WORDS):
            return 1
        return 0

    @property
    def role(self) -> str | None:
        """The signal group the name suggests; a name without one (``x``, ``xyz[0]``) takes
        its stream's (``vehicle_angular_velocity``), and is a position in a CSV."""
        tokens = set(self.tokens) - NEUTRAL_TOKENS
        if not tokens and self.stream != "csv":
            tokens = set(re.split(r"[^a-z0-9]+", self.stream.lower())) - {""}
        elif not tokens:
            return "position"
        for role, words in ROLE_TOKENS:
            if tokens & words:
                return role
        return None


def field_groups(stream: str, names: list[str], start: int = 0) -> list[Candidate]:
    """Candidate groups among one stream's field names, by axis letters, indices and angles.

    Parameters
    ----------
    stream
        The stream's name (``csv`` for a CSV file).
    names
        Its field names, in log order.
    start
        Order number of the first field, to keep candidates in log order across streams.

    Returns
    -------
    list of Candidate
        Vectors ``x y z`` (or ``e n u``, ``n e d``), quaternions ``w x y z`` or four indexed
        fields, Euler angles ``roll pitch yaw`` and indexed groups of four or more.
    """
    letters: dict[str, dict[str, tuple[int, str]]] = {}
    indices: dict[str, dict[int, tuple[int, str]]] = {}
    angles: dict[str, dict[str, tuple[int, str]]] = {}
    for pos, name in enumerate(names):
        low = name.lower()
        for i, ch in enumerate(low):
            if ch in AXIS_LETTERS and (i + 1 == len(low) or not low[i + 1].isalnum()):
                if i == 0 or not low[i - 1].isdigit():
                    key = name[:i] + "{}" + name[i + 1 :]
                    letters.setdefault(key, {}).setdefault(ch, (pos, name))
        match = re.match(r"^(.*?)(?:\[(\d+)\]|(\d+))$", name)
        if match:
            bracket = match.group(2) is not None
            key = match.group(1) + ("[#]" if bracket else "#")
            index = int(match.group(2) if bracket else match.group(3))
            indices.setdefault(key, {}).setdefault(index, (pos, name))
        for angle in ("roll", "pitch", "yaw"):
            i = low.rfind(angle)  # "controller" holds a "roll": take a word's start only
            if i >= 0 and (i == 0 or not low[i - 1].isalpha() or name[i].isupper()):
                key = name[:i] + "{}" + name[i + len(angle) :]
                angles.setdefault(key, {}).setdefault(angle, (pos, name))
    out: list[Candidate] = []
    for key, axes in letters.items():
        for order, kind, world in (("wxyz", "quaternion", ""), ("xyz", "vector", ""),
                                   ("enu", "vector", "enu"), ("ned", "vector", "ned")):  # fmt: skip
            if set(order) <= set(axes) and (kind == "quaternion" or "w" not in axes):
                fields = tuple(axes[a][1] for a in order)
                out.append(Candidate(stream, fields, key, kind, world, start + axes[order[0]][0]))
                break
    for key, members in indices.items():
        run = _consecutive(members)
        if len(run) >= 3:
            fields = tuple(members[i][1] for i in run)
            kind = {3: "vector", 4: "quaternion_indexed"}.get(len(run), "indexed")
            first = start + members[run[0]][0]
            out.append(Candidate(stream, fields, key, kind, "", first))
            if len(run) == 4:  # four commands look like a quaternion's slots by name alone
                out.append(Candidate(stream, fields, key, "indexed", "", first))
    for key, members in angles.items():
        if len(members) == 3:
            fields = tuple(members[a][1] for a in ("roll", "pitch", "yaw"))
            first = start + members["roll"][0]
            out.append(Candidate(stream, fields, key, "euler", "", first))
    return sorted(out, key=lambda c: c.order)


def _consecutive(members: dict[int, Any]) -> list[int]:
    """The longest run of indices from 0 or 1 upwards present in `members`."""
    for first in (0, 1):
        run = []
        while first + len(run) in members:
            run.append(first + len(run))
        if len(run) >= 3:
            return run
    return []
