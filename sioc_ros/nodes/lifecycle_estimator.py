"""The managed (lifecycle) estimator ``sioc_estimator`` (console script ``lifecycle_estimator``).

The same node as :mod:`sioc_ros.nodes.estimator` (same name, parameters, topics,
service, diagnostics), brought up through the ROS 2 lifecycle (``rclpy.lifecycle``) as
Nav2-style systems and ``ros2 lifecycle set`` do:

- start: *unconfigured*, with only the lifecycle services (``~/change_state``,
  ``~/get_state``, ...) and the parameter services;
- ``configure``: reads and validates the parameters and builds the estimator; a bad
  parameter fails the transition (back to *unconfigured*), logged naming the key;
- ``activate``: subscribes to the input and creates the publishers, ``~/reset`` and the
  diagnostics timer; ``deactivate`` destroys them again (nothing is received or
  published while *inactive*; the estimate so far is kept);
- ``cleanup``: drops the estimator (back to *unconfigured*; configure reads the
  parameters again); ``shutdown``: destroys everything (*finalized*), and the process
  exits 0.
"""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING, Any

from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.lifecycle import LifecycleNodeMixin, State, TransitionCallbackReturn

from sioc_core.errors import ConfigError
from sioc_ros.nodes.common import run
from sioc_ros.nodes.estimator import NODE_NAME, EstimatorNode

if TYPE_CHECKING:
    from collections.abc import Sequence

__all__ = ['LifecycleEstimatorNode', 'main']


class LifecycleEstimatorNode(LifecycleNodeMixin, EstimatorNode):
    """:class:`~sioc_ros.nodes.estimator.EstimatorNode` as a managed node (module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        EstimatorNode.__init__(self, start=False, **kwargs)
        LifecycleNodeMixin.__init__(self, enable_communication_interface=True)
        self.finished = False
        self._active = False
        self.log.info('unconfigured: waiting for configure (lifecycle node)')

    def on_configure(self, state: State) -> TransitionCallbackReturn:
        """Read the parameters, build the estimator (FAILURE naming a bad parameter)."""
        del state
        try:
            self._configure()
        except (ConfigError, InvalidParameterTypeException,
                InvalidParameterValueException, ValueError) as exc:
            self.log.error(f'configure failed: bad parameter {exc}')
            return TransitionCallbackReturn.FAILURE
        self.log.info('configured')
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: State) -> TransitionCallbackReturn:
        """Subscribe and publish."""
        del state
        self._activate()
        self._active = True
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: State) -> TransitionCallbackReturn:
        """Stop subscribing and publishing (the estimate is kept)."""
        del state
        self._stop_interfaces()
        self.log.info('deactivated')
        return TransitionCallbackReturn.SUCCESS

    def on_cleanup(self, state: State) -> TransitionCallbackReturn:
        """Drop the estimator: the next configure starts from the parameters again."""
        del state
        self._stop_interfaces()
        del self.live
        self.log.info('cleaned up')
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: State) -> TransitionCallbackReturn:
        """Destroy everything; the process then exits 0."""
        del state
        self._stop_interfaces()
        self.finished = True
        self.log.info('shut down')
        return TransitionCallbackReturn.SUCCESS

    def _stop_interfaces(self) -> None:
        if self._active:
            self._deactivate()
            self._active = False


def main(args: Sequence[str] | None = None) -> int:
    """Console script ``lifecycle_estimator``."""
    return run(LifecycleEstimatorNode, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
