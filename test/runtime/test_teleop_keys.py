"""Teleop's key map (control.teleop_keys): keys decoded, nudges, typed angles, modes, the view."""

from binaural_ssl.control.teleop_keys import Command, decode_keys, TeleopState


def test_decode_keys():
    """Arrows, Enter, Backspace, Escape, Ctrl-C and printable characters are named."""
    data = b'\x1b[Da\x1b[C\x1bOD-3\x7f0\r\x1b\x03q\x01'
    assert decode_keys(data) == ['left', 'a', 'right', 'left', '-', '3', 'backspace', '0',
                                 'enter', 'escape', 'ctrl-c', 'q']


def test_nudges_are_relative_to_the_current_target():
    """Left is positive (REP 103); the base is the controller's target, else the yaw."""
    state = TeleopState(step_deg=15.0)
    assert state.handle_key('left') == [Command('goal', goal_deg=15.0)]
    state.yaw_deg = 40.0
    assert state.handle_key('right') == [Command('goal', goal_deg=25.0)]
    state.update_status({'target_deg': -30.0, 'mode': 'track'})
    assert state.handle_key('a') == [Command('goal', goal_deg=-15.0)]
    assert state.handle_key('c') == [Command('goal', goal_deg=0.0)]


def test_typing_an_angle():
    """Digits start an entry, Backspace edits, Enter sends, Escape cancels, junk is refused."""
    state = TeleopState()
    for key in '-35':
        assert state.handle_key(key) == []
    assert state.handle_key('backspace') == []
    assert any('> -3' in line for line in state.render())
    assert state.handle_key('enter') == [Command('goal', goal_deg=-3.0)]
    assert state.entry is None
    state.handle_key('4')
    state.handle_key('escape')
    assert state.entry is None and 'cancelled' in state.message
    for key in '1-':
        state.handle_key(key)
    assert state.handle_key('enter') == [] and 'not an angle' in state.message


def test_mode_and_ear_cycle_and_quit():
    """Cycle the mode with m (from the controller's mode), the ear with e; quit with q."""
    state = TeleopState()
    assert state.handle_key('m') == [Command('parameters', parameters={'mode': 'track'})]
    state.update_status({'mode': 'track', 'preferred_ear': 'auto'})
    assert state.handle_key('m') == [Command('parameters', parameters={'mode': 'listen'})]
    state.update_status({'mode': 'hold', 'preferred_ear': 'right'})
    assert state.handle_key('m') == [Command('parameters', parameters={'mode': 'track'})]
    assert state.handle_key('e') == [Command('parameters', parameters={'preferred_ear': 'auto'})]
    assert state.handle_key('q') == [Command('quit')]
    assert state.handle_key('ctrl-c') == [Command('quit')]
    assert state.handle_key('z') == [] and 'unknown key' in state.message


def test_render_shows_the_head_state():
    """The screen shows mode, lock, yaw, target, talker, ear and the reason."""
    state = TeleopState()
    assert 'no status yet' in state.render()[0]
    state.update_status({'mode': 'listen', 'state': 'listening', 'locked': True,
                         'iterations_to_lock': 2, 'target_deg': -50.0,
                         'talker_world_deg': 0.5, 'ear': 'left', 'reason': None})
    state.yaw_deg = -49.8
    text = '\n'.join(state.render())
    for part in ('mode: listen', 'locked: yes', 'iterations to lock: 2', 'yaw: -49.8 deg',
                 'target: -50.0 deg', 'talker: +0.5 deg', 'ear: left', 'reason: -', 'q  quit'):
        assert part in text
