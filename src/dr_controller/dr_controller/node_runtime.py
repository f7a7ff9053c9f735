"""Running rclpy nodes: the executor choice and the Jazzy ``main()`` pattern.

The EventsExecutor is several times faster than the SingleThreadedExecutor here
(shared/docs/measured-limits.md); a loop of ``spin_once`` with a timeout, rather than
``spin()``, shuts down cleanly.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from .parameters import ParameterError


class NodeFinished(Exception):  # noqa: N818 -- a signal, not an error
    """Raised from a callback to end the spin loop with an exit code."""

    def __init__(self, code: int = 0, message: str = '') -> None:
        super().__init__(message)
        self.code = code
        self.message = message


def make_executor(kind: str = 'events', context: rclpy.context.Context | None = None):  # noqa: ANN201
    """An executor by name: ``events`` (rclpy.experimental.EventsExecutor) or ``single``."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    if kind == 'single':
        return SingleThreadedExecutor(context=context)
    msg = f'executor must be events or single (got {kind!r})'
    raise ValueError(msg)


def spin_until_finished(executor, nodes: Sequence[Node], timeout_sec: float = 0.1) -> int:  # noqa: ANN001
    """Spin until a callback raises :class:`NodeFinished`, Ctrl-C or shutdown."""
    for node in nodes:
        executor.add_node(node)
    try:
        while rclpy.ok(context=executor.context):
            executor.spin_once(timeout_sec=timeout_sec)
    except NodeFinished as done:
        if done.message:
            stream = sys.stderr if done.code else sys.stdout
            print(done.message, file=stream, flush=True)
        return done.code
    except (KeyboardInterrupt, ExternalShutdownException):
        return 130
    return 0


def run(factory: Callable[[], Node], args: Sequence[str] | None = None,
        executor: str = 'events') -> int:
    """``main()`` of a node: init, build, spin, clean up; exit code 2 on bad parameters."""
    rclpy.init(args=args)
    node = None
    try:
        try:
            node = factory()
        except ParameterError as err:
            print(f'error: {err}', file=sys.stderr, flush=True)
            return 2
        return spin_until_finished(make_executor(executor), [node])
    except KeyboardInterrupt:
        return 130
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
