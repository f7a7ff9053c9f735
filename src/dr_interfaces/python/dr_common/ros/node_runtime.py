"""Running rclpy nodes: the executor choice and the Jazzy ``main()`` pattern.

The EventsExecutor is several times faster than the SingleThreadedExecutor here
(measured on the 2-core machine: docs/results.md). Nodes stop the spin by completing a future
(:func:`request_exit`), so the executor stays in its own loop between events
(``spin_until_future_complete``) instead of returning to Python after every callback,
as a ``spin_once`` loop would (that costs about 9 us an event); ``spin()`` in a
background thread was seen to hang at shutdown and is not used. The spin always has a
timeout: without one, the EventsExecutor of the pinned rclpy kept a CPU busy in a probe
with two timers (5.8 s of CPU in a 5.5 s run, against 0.66 s with ``timeout_sec=1.0``).
"""

from __future__ import annotations

import difflib
import gc
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.clock import Clock, ClockType
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.task import Future
from rclpy.timer import Timer

from dr_common.parameters import ROS_STANDARD_PARAMETERS, ParameterError
from dr_common.ros.dds_profile import DDS_PROFILES as DDS_PROFILES  # re-exported
from dr_common.ros.dds_profile import use_project_dds_profile as use_project_dds_profile
from dr_common.ros.parameters import unknown_overrides
from dr_common.startup_trace import mark


def _first_line(err: Exception) -> str:
    """Return rcl's message without its C traceback (``, at ./src/...`` and after)."""
    text = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
    return text.split(', at ')[0]


def request_exit(node: Node, code: int = 0, message: str = '') -> None:
    """Ask the spin to end with ``code`` (printing ``message``) after this callback.

    Raising from a callback would do it too, but the executors log that as a fatal
    error; a finished run is not one.
    """
    if getattr(node, 'exit_request', None) is None:
        request = (code, message)
        node.exit_request = request  # type: ignore[attr-defined]
        future = getattr(node, 'exit_future', None)
        if future is not None and not future.done():
            future.set_result(request)


def exit_request(nodes: Sequence[Node]) -> tuple[int, str] | None:
    """Return the first exit request among ``nodes`` (None if none asked to stop)."""
    for node in nodes:
        request: tuple[int, str] | None = getattr(node, 'exit_request', None)
        if request is not None:
            return request
    return None


def watch_exit(nodes: Sequence[Node]) -> Future:
    """Return a future that completes when one of ``nodes`` calls :func:`request_exit`."""
    future = Future()
    for node in nodes:
        node.exit_future = future  # type: ignore[attr-defined]
    request = exit_request(nodes)
    if request is not None:
        future.set_result(request)
    return future


def wall_timer(node: Node, period: float, callback: Callable[[], None]) -> Timer:
    """Create a timer on the steady (wall) clock, whatever ``use_sim_time`` says.

    Watchdogs and timeouts must keep running when simulated time stops: on the node's
    clock under ``use_sim_time`` they would wait for /clock, which stops with the loop.
    """
    return node.create_timer(period, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))


def make_executor(kind: str = 'events',
                  context: rclpy.context.Context | None = None) -> Executor:
    """Make an executor by name: ``events`` (rclpy.experimental.EventsExecutor) or ``single``."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    if kind == 'single':
        return SingleThreadedExecutor(context=context)
    msg = f'executor must be events or single (got {kind!r})'
    raise ValueError(msg)


def spin_until_finished(executor: Executor, nodes: Sequence[Node],
                        timeout_sec: float = 1.0) -> int:
    """Spin until a node calls :func:`request_exit`, Ctrl-C or shutdown; the exit code."""
    for node in nodes:
        executor.add_node(node)
    future = watch_exit(nodes)
    try:
        while rclpy.ok(context=executor.context) and not future.done():
            executor.spin_until_future_complete(future, timeout_sec=timeout_sec)
    except (KeyboardInterrupt, ExternalShutdownException):
        return 130
    request = exit_request(nodes)
    if request is None:
        return 0
    code, message = request
    if message:
        print(message, file=sys.stderr if code else sys.stdout, flush=True)
    return code


class NodeSetupError(RuntimeError):
    """A node cannot start with the arguments it was given (the message says why)."""


def unknown_parameter_message(nodes: Sequence[Node]) -> str:
    """One line per node that was given parameters no node declared; '' if none."""
    known = [p for node in nodes for p in node._parameters]  # noqa: SLF001
    lines = []
    for name, keys in unknown_overrides(nodes).items():
        hints = [f'{key} (did you mean {close[0]}?)' if close else key
                 for key in keys for close in [difflib.get_close_matches(key, known, n=1)]]
        lines.append(f'{name}: unknown parameter(s) {", ".join(hints)}')
    return '\n'.join(lines)


def parameter_files(args: Sequence[str]) -> list[str]:
    """Return the ``--params-file`` paths in ``args`` (after ``--ros-args``)."""
    return [args[i + 1] for i, arg in enumerate(args[:-1]) if arg == '--params-file']


def _refuse_empty_parameter_files(args: Sequence[str]) -> None:
    """Refuse an empty parameter file: it would run every default without a word.

    As the offline tools refuse an empty scenario. A missing or unparsable file is left
    to rcl (its own one-line error).
    """
    for path in parameter_files(args):
        try:
            text = Path(path).read_text(encoding='utf-8')
        except OSError:
            continue
        if not any(line.strip() and not line.lstrip().startswith('#')
                   for line in text.splitlines()):
            msg = (f'--params-file {path} is empty: it would run every default without a '
                   'word (give it at least one node section)')
            raise NodeSetupError(msg)


def _warn_unmatched_sections(nodes: Sequence[Node], args: Sequence[str]) -> None:
    """Warn for each node in a namespace that got nothing from the parameter file."""
    if not parameter_files(args):
        return
    for node in nodes:
        given = set(node._parameter_overrides) - set(ROS_STANDARD_PARAMETERS)  # noqa: SLF001
        if node.get_namespace() != '/' and not given:
            name = node.get_name()
            node.get_logger().warning(
                f'the parameter file has nothing for {node.get_fully_qualified_name()}: a '
                f'section {name!r} matches only /{name}; name it /**/{name} (any namespace) '
                f'or {node.get_fully_qualified_name()}. Running with the defaults.')


def build_nodes(factories: Sequence[Callable[[], Node]], args: Sequence[str] | None,
                setup_errors: tuple[type[Exception], ...] = (ParameterError,)) -> list[Node]:
    """``rclpy.init(args)`` and the nodes, or :class:`NodeSetupError` (rclpy shut down).

    Refused, each with one line: arguments rcl cannot parse (a missing or unparsable
    ``--params-file``), a node whose parameters fail its model (``setup_errors``), and
    parameters no node of the process declares (a misspelled key would otherwise leave
    its default in force, silently).
    """
    given = sys.argv if args is None else args
    use_project_dds_profile()
    _refuse_empty_parameter_files(given)
    who = Path(sys.argv[0]).name  # the executable, for the start-up marks
    try:
        rclpy.init(args=args)  # type: ignore[arg-type]  # rcl takes any sequence of str
    except RCLError as err:
        raise NodeSetupError(_first_line(err)) from None
    mark(who, 'rclpy initialised')
    nodes: list[Node] = []
    refused: tuple[type[Exception], ...] = (NodeSetupError, *setup_errors)
    try:
        for make in factories:
            nodes.append(make())
        message = unknown_parameter_message(nodes)
        if message:
            raise NodeSetupError(message)
        _warn_unmatched_sections(nodes, given)
        mark(who, 'nodes constructed')
    except refused as err:
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.try_shutdown()
        raise NodeSetupError(str(err)) from None
    return nodes


def run(factory: Callable[[], Node] | Sequence[Callable[[], Node]],
        args: Sequence[str] | None = None, executor: str | None = None,
        setup_errors: tuple[type[Exception], ...] = (ParameterError,)) -> int:
    """Run ``main()`` of a node, or of several composed in one process: init, build, spin.

    Several factories make one process with one executor (as ros2_control's
    controller_manager holds the hardware interface and the controllers): messages
    between them stay in the process. Once the nodes are built, the garbage collector
    freezes what exists (a full collection of everything rclpy imports takes 15-25 ms
    here, a stall of the loop); later collections scan only what the loop allocates.

    ``executor`` None: the EventsExecutor, unless a node built says it needs the
    SingleThreadedExecutor (its ``required_executor`` attribute, from its parameters).

    Exit codes: what a node asked for (:func:`request_exit`), 2 if the nodes cannot
    start (:func:`build_nodes`: bad arguments or parameters), 130 on Ctrl-C.
    """
    factories = [factory] if callable(factory) else list(factory)
    try:
        nodes = build_nodes(factories, args, setup_errors)
    except NodeSetupError as err:
        for line in str(err).splitlines():
            print(f'error: {line}', file=sys.stderr, flush=True)
        return 2
    try:
        if executor is None:
            needs = {getattr(node, 'required_executor', 'events') for node in nodes}
            executor = 'single' if 'single' in needs else 'events'
        gc.collect()
        gc.freeze()
        return spin_until_finished(make_executor(executor), nodes)
    except KeyboardInterrupt:
        return 130
    finally:
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.try_shutdown()
