"""
The ASR bridge's run-time controls over ROS (issue 30): swap the domain, mute recognition.

- Parameter ``domain_path``, settable at run time (``ros2 param set``): the file is read and
  checked, then sent to the recognizer; a bad file is refused with its one-line reason and the
  old domain stays (``ros2 param set`` prints "Setting parameter failed: ...").
- ``asr/reload_domain`` (std_srvs/Trigger): read ``domain_path`` again (the file edited in
  place); ``success`` false and the reason in ``message`` when it is refused.
- ``asr/mute`` (std_srvs/SetBool): ``data`` true mutes, false unmutes; ``message`` says what
  changed. While muted, audio is counted and no utterance is recognized.

The logic is ``binaural_ssl.speech.controls`` (no rclpy); its state is in ``/asr/status``.
"""

from typing import Callable

from binaural_ssl.nodes.topics import ASR_MUTE, ASR_RELOAD_DOMAIN
from binaural_ssl.speech.controls import DomainControl, MuteGate
from rcl_interfaces.msg import SetParametersResult
from std_srvs.srv import SetBool, Trigger


class AsrServices:
    """The controls of one bridge: built before its recognizer, started once it exists."""

    def __init__(self, node, *, sentences: list[str], path: str,
                 on_change: Callable[[], None]) -> None:
        self._node = node
        self._on_change = on_change
        self._recognizer = None
        self.domain = DomainControl(sentences, path)
        self.mute = MuteGate()

    def start(self, recognizer) -> None:
        """Offer the services and take ``domain_path`` changes, for ``recognizer``."""
        self._recognizer = recognizer
        self._node.create_service(SetBool, ASR_MUTE, self._on_mute)
        self._node.create_service(Trigger, ASR_RELOAD_DOMAIN, self._on_reload)
        self._node.add_on_set_parameters_callback(self._on_set_parameters)

    @property
    def status(self) -> dict:
        """Return the ``/asr/status`` fields of the domain and of muting."""
        return {**self.domain.status, **self.mute.status}

    def on_domain(self, serial: int, error: str | None) -> None:
        """Take the recognizer's answer to a domain swap (its thread): log it, new status."""
        applied, line = self.domain.applied(serial, error)
        # One severity per call site (rclpy refuses a logging call that changes it).
        if line and applied:
            self._node.get_logger().info(line)
        elif line:
            self._node.get_logger().error(line)
        self._on_change()

    def _request(self, path: str) -> tuple[bool, str]:
        sent, line = self.domain.request(path, self._recognizer)
        if sent:
            self._node.get_logger().info(line)
        else:
            self._node.get_logger().warning(line)
        self._on_change()
        return sent, line

    def _on_set_parameters(self, params) -> SetParametersResult:
        for param in params:
            if param.name == 'domain_path':
                sent, line = self._request(param.value)
                if not sent:
                    return SetParametersResult(successful=False, reason=line)
        return SetParametersResult(successful=True)

    def _on_reload(self, request: Trigger.Request, response: Trigger.Response):
        response.success, response.message = self._request(
            self._node.get_parameter('domain_path').value)
        return response

    def _on_mute(self, request: SetBool.Request, response: SetBool.Response):
        response.message = self.mute.set_muted(bool(request.data))
        response.success = True
        self._node.get_logger().info(response.message)
        self._on_change()
        return response
