"""
The keyboard teleop's core: bytes -> key names -> commands, and the screen text (no ROS).

``teleop`` (binaural_ssl/nodes/teleop.py) reads raw bytes from the terminal, feeds them to
:func:`decode_keys` and :meth:`TeleopState.handle_key`, executes the returned commands (a goal
on ``/head/goal``, parameters through the controller's parameter service, quit) and prints
:meth:`TeleopState.render`. All of it is testable without a terminal or ROS.
"""

from dataclasses import dataclass, field

from binaural_ssl.control.config import EARS, MODES

NUDGE_STEP_DEG = 10.0
"""Default nudge per key press (deg)."""

HELP = ('keys: <- / a  left    -> / d  right    0-9 . - then Enter  go to angle    '
        'c  centre    m  mode    e  ear    q  quit')

_ESCAPES = {
    b'\x1b[D': 'left', b'\x1bOD': 'left', b'\x1b[C': 'right', b'\x1bOC': 'right',
    b'\x1b[A': 'up', b'\x1bOA': 'up', b'\x1b[B': 'down', b'\x1bOB': 'down',
}
_SINGLE = {b'\r': 'enter', b'\n': 'enter', b'\x7f': 'backspace', b'\x08': 'backspace',
           b'\x1b': 'escape', b'\x03': 'ctrl-c', b'\x04': 'ctrl-d'}


def decode_keys(data: bytes) -> list[str]:
    """
    Split raw terminal bytes into key names.

    Arrow keys (``ESC [ D`` etc.) become ``left``/``right``/``up``/``down``; Enter,
    Backspace, Escape, Ctrl-C and Ctrl-D get names; printable characters stand for
    themselves; anything else is skipped.
    """
    keys = []
    i = 0
    while i < len(data):
        three = data[i:i + 3]
        if three in _ESCAPES:
            keys.append(_ESCAPES[three])
            i += 3
            continue
        one = data[i:i + 1]
        if one in _SINGLE:
            keys.append(_SINGLE[one])
        elif 32 <= one[0] < 127:
            keys.append(one.decode('ascii'))
        i += 1
    return keys


@dataclass(frozen=True)
class Command:
    """
    What the teleop must do for a key.

    ``kind`` is ``goal`` (``goal_deg`` set: publish a world-frame goal), ``parameters``
    (``parameters`` set: set these controller parameters) or ``quit``.
    """

    kind: str
    goal_deg: float | None = None
    parameters: dict = field(default_factory=dict)


class TeleopState:
    """
    The teleop's view of the head and its key handling.

    Parameters
    ----------
    step_deg
        Nudge per key press (deg).
    controller
        Name of the controller node (shown on screen).

    """

    def __init__(self, *, step_deg: float = NUDGE_STEP_DEG,
                 controller: str = 'head_controller_node') -> None:
        self.step_deg = float(step_deg)
        self.controller = controller
        self.status: dict = {}
        self.yaw_deg: float | None = None
        self.entry: str | None = None
        self.message = ''
        self.last_goal_deg: float | None = None
        self._requested_ear = 'auto'

    def update_status(self, status: dict) -> None:
        """Store the latest ``/head_controller/status`` dict."""
        self.status = dict(status)

    def _base_deg(self) -> float:
        for value in (self.status.get('target_deg'), self.yaw_deg,
                      self.status.get('yaw_deg'), self.last_goal_deg):
            if value is not None:
                return float(value)
        return 0.0

    def _goal(self, goal_deg: float) -> list[Command]:
        self.last_goal_deg = goal_deg
        self.message = f'goal {goal_deg:+.1f} deg'
        return [Command('goal', goal_deg=goal_deg)]

    def handle_key(self, key: str) -> list[Command]:
        """Return the commands for one key (see :data:`HELP`); update the screen state."""
        if self.entry is not None:
            return self._handle_entry(key)
        if key in ('q', 'Q', 'ctrl-c', 'ctrl-d'):
            return [Command('quit')]
        if key in ('left', 'a', 'h'):
            return self._goal(self._base_deg() + self.step_deg)
        if key in ('right', 'd', 'l'):
            return self._goal(self._base_deg() - self.step_deg)
        if key == 'c':
            return self._goal(0.0)
        if key == 'm':
            mode = self.status.get('mode')
            following = MODES[(MODES.index(mode) + 1) % len(MODES)] if mode in MODES \
                else MODES[0]
            self.message = f'mode -> {following}'
            return [Command('parameters', parameters={'mode': following})]
        if key == 'e':
            ear = self.status.get('preferred_ear') or self._requested_ear
            following = EARS[(EARS.index(ear) + 1) % len(EARS)] if ear in EARS else EARS[0]
            self._requested_ear = following
            self.message = f'preferred ear -> {following}'
            return [Command('parameters', parameters={'preferred_ear': following})]
        if key in '0123456789-+.' and len(key) == 1:
            self.entry = key
            return []
        self.message = f'unknown key {key!r}; {HELP}'
        return []

    def _handle_entry(self, key: str) -> list[Command]:
        if key == 'enter':
            text, self.entry = self.entry, None
            try:
                return self._goal(float(text))
            except ValueError:
                self.message = f'not an angle: {text!r}'
                return []
        if key == 'backspace':
            self.entry = self.entry[:-1] or None
        elif key in ('escape', 'ctrl-c'):
            self.entry = None
            self.message = 'angle entry cancelled'
        elif len(key) == 1 and key in '0123456789-+.':
            self.entry += key
        return []

    def render(self) -> list[str]:
        """Return the screen lines (state of the head, the angle being typed, help)."""
        s = self.status

        def angle(value):
            return '-' if value is None else f'{float(value):+.1f} deg'

        yaw = self.yaw_deg if self.yaw_deg is not None else s.get('yaw_deg')
        lock = s.get('iterations_to_lock')
        lines = [
            f'binaural_ssl teleop - controller {self.controller}'
            + ('' if s else ' (no status yet: is it running?)'),
            f'mode: {s.get("mode", "?")}   state: {s.get("state", "?")}   locked: '
            f'{"yes" if s.get("locked") else "no"}   iterations to lock: '
            f'{"-" if lock is None else lock}',
            f'yaw: {angle(yaw)}   target: {angle(s.get("target_deg"))}   talker: '
            f'{angle(s.get("talker_world_deg"))}   ear: {s.get("ear") or "-"}',
            f'reason: {s.get("reason") or "-"}',
        ]
        if self.entry is not None:
            lines.append(f'angle (deg, Enter to go, Esc to cancel)> {self.entry}')
        lines.append(self.message)
        lines.append(HELP)
        return lines
