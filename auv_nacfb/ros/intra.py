"""Intra-process delivery between the nodes of one container process (``component_container``).

rclpy has no intra-process communication: two nodes of one process exchange every message
through the middleware (Python to C conversion, CDR serialisation, the DDS writer and
reader, deserialisation, a new Python message per subscription). In lockstep that is
most of a step's cost (docs/performance.md, "Node graph"). This module gives the nodes
of one container what rclcpp's intra-process communication gives C++ components:

* A message published on a topic that a node of the same container subscribes to is
  handed to that subscription's callback as the same Python object (no copy, no
  serialisation; callbacks must not modify messages they receive, which ours never do).
* It is published through the middleware as well, and only then, when a subscription
  outside the container is matched (the recorder, a viewer, ``ros2 topic echo``), or
  always for a transient-local topic (the writer keeps it for late subscribers):
  ``publisher.get_subscription_count()`` of the DDS writer counts only those, because the
  container's own subscriptions to such a topic are not middleware subscriptions.
* Delivery is asynchronous as over DDS: a publish queues the message; the container's
  loop (:meth:`Bus.spin_once`) hands queued messages over, first in first out, in rounds
  between which the executor runs its ready timers and middleware callbacks, never inside
  the publishing callback.
* ``/clock``: the compute nodes' rclpy ``TimeSource`` subscriptions are replaced by local
  delivery to the same ``TimeSource.clock_callback``, so simulated time behaves exactly
  as with ``use_sim_time`` over DDS, without one ``/clock`` message per node per step.

Which topics are served in-process is decided once every node of the container exists
(:meth:`Bus.finalize`): a subscription whose topic has a publisher in the container, with
volatile durability, is local; every other subscription (a topic published outside, a
transient-local one such as ``desired_path``) is created as a normal middleware
subscription then. A publisher outside the container of a topic served in-process would
not be heard, so the container watches the graph and names such a publisher in an ERROR
line (:meth:`Bus.check_outside_publishers`); a run with one is a misconfiguration (two
sources of ``wrench_cmd``) in every arrangement.

Outside a container (:func:`current` is None) :mod:`auv_nacfb.ros.conversions` creates
plain rclpy publishers and subscriptions: a node run alone is unchanged.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from typing import Any

from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.subscription import Subscription
from rosgraph_msgs.msg import Clock

CLOCK_TOPIC = '/clock'
#: s (wall): while messages are queued, the executor gets a turn at least this often, so a
#: timer or a middleware message waits at most about this long behind in-process traffic.
EXECUTOR_SLICE = 0.002

_current: Bus | None = None


def _callback_name(callback: Callable[[Any], None], msg: Any) -> str:
    """Name a callback for an error line: ``/auv/nacfb_controller on_path_error (Float64...)``."""
    owner = getattr(callback, '__self__', None)
    node = getattr(owner, 'node', owner)
    where = node.get_fully_qualified_name() if isinstance(node, Node) else ''
    return (f'{where} {getattr(callback, "__name__", repr(callback))} '
            f'({type(msg).__name__})').strip()


def current() -> Bus | None:
    """Return the bus of this process's container, or None (a node process of its own)."""
    return _current


def install(bus: Bus | None) -> None:
    """Make ``bus`` the one :mod:`auv_nacfb.ros.conversions` uses (None: no container)."""
    global _current
    _current = bus


class LocalPublisher:
    """A publisher whose messages reach the container's subscriptions directly.

    Behaves as the rclpy :class:`~rclpy.publisher.Publisher` it wraps for everything the
    nodes use: ``publish``, ``topic_name``, ``get_subscription_count`` (the middleware's
    matches plus the container's own subscriptions), ``destroy``.
    """

    def __init__(self, bus: Bus, publisher: Publisher) -> None:
        self.bus = bus
        self.dds = publisher
        self.topic_name = publisher.topic_name
        self.local: list[Callable[[Any], None]] = []   # set by Bus.finalize
        # a transient-local (latched) message is kept by the writer for late subscribers
        self.latched = publisher.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
        self.published = 0
        self.published_dds = 0

    def publish(self, msg: Any) -> None:
        """Queue ``msg`` for the local subscriptions; publish it to outside subscribers."""
        self.published += 1
        queue = self.bus.queue
        for callback in self.local:
            queue.append((callback, msg))
        if self.latched or self.dds.get_subscription_count() > 0:
            self.published_dds += 1
            self.dds.publish(msg)

    def get_subscription_count(self) -> int:
        """Count the matched subscriptions: outside ones plus the container's own."""
        return self.dds.get_subscription_count() + len(self.local)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.dds, name)


class LocalSubscription:
    """A subscription the container serves in-process or, failing that, over the middleware.

    Until :meth:`Bus.finalize` it only records what the node asked for; then it is either
    local (``dds`` None) or holds the middleware subscription it created (``dds``).
    """

    def __init__(self, node: Node, msg_type: type, topic: str, callback: Callable[[Any], None],
                 qos: QoSProfile) -> None:
        self.node = node
        self.msg_type = msg_type
        self.topic = topic
        self.callback = callback
        self.qos = qos
        self.topic_name = node.resolve_topic_name(topic)
        self.dds: Subscription | None = None
        self.local = False

    def get_publisher_count(self) -> int:
        """Count the publishers of the topic in the graph (the container's included)."""
        if self.dds is not None:
            return self.dds.get_publisher_count()
        return self.node.count_publishers(self.topic_name)

    def destroy(self) -> bool:
        """Stop the delivery: the middleware subscription, or the in-process one."""
        bus = current()
        if self.local and bus is not None:
            bus.remove(self)
        return self.dds.destroy() if self.dds is not None else True


class Bus:
    """The intra-process message bus of one container process (module docstring)."""

    def __init__(self) -> None:
        self.queue: deque[tuple[Callable[[Any], None], Any]] = deque()
        self.publishers: list[LocalPublisher] = []
        self.subscriptions: list[LocalSubscription] = []
        self.local_topics: set[str] = set()
        self.finalized = False
        self.delivered = 0
        self.executor_turn = 0.0
        self.failed_in: str | None = None   # the callback that raised, for the error line
        self.reported: set[str] = set()

    # --- what conversions.publisher / conversions.subscription call --------------------------

    def publisher(self, publisher: Publisher) -> LocalPublisher:
        """Wrap ``publisher`` (created by the node) for local delivery."""
        wrapped = LocalPublisher(self, publisher)
        self.publishers.append(wrapped)
        if self.finalized:
            self._connect(wrapped)
        return wrapped

    def subscription(self, node: Node, msg_type: type, topic: str,
                     callback: Callable[[Any], None], qos: QoSProfile) -> LocalSubscription:
        """Record a subscription; it is connected by :meth:`finalize`."""
        sub = LocalSubscription(node, msg_type, topic, callback, qos)
        self.subscriptions.append(sub)
        if self.finalized:
            self._connect_subscription(sub)
        return sub

    # --- set-up -------------------------------------------------------------------------------

    def finalize(self, nodes: list[Node]) -> None:
        """Connect every recorded subscription, once all the container's nodes exist."""
        published = {pub.topic_name for pub in self.publishers}
        for sub in self.subscriptions:
            self._connect_subscription(sub, published)
        if CLOCK_TOPIC in published:
            for node in nodes:
                self._local_clock(node, published)
        self.finalized = True

    def _connect_subscription(self, sub: LocalSubscription,
                              published: set[str] | None = None) -> None:
        if published is None:
            published = {pub.topic_name for pub in self.publishers}
        volatile = sub.qos.durability != DurabilityPolicy.TRANSIENT_LOCAL
        if volatile and sub.topic_name in published:
            sub.local = True
            self.local_topics.add(sub.topic_name)
        else:
            sub.dds = sub.node.create_subscription(sub.msg_type, sub.topic, sub.callback,
                                                   sub.qos)
        for pub in self.publishers:
            if sub.local and pub.topic_name == sub.topic_name:
                pub.local.append(sub.callback)

    def _connect(self, pub: LocalPublisher) -> None:
        pub.local = [sub.callback for sub in self.subscriptions
                     if sub.local and sub.topic_name == pub.topic_name]

    def remove(self, sub: LocalSubscription) -> None:
        """Deliver nothing more to ``sub`` (destroyed); queued messages for it are dropped."""
        if sub in self.subscriptions:
            self.subscriptions.remove(sub)
        for pub in self.publishers:
            pub.local = [cb for cb in pub.local if cb is not sub.callback]
        kept = [item for item in self.queue if item[0] is not sub.callback]
        self.queue.clear()
        self.queue.extend(kept)

    def _local_clock(self, node: Node, published: set[str]) -> None:
        """Deliver /clock to ``node``'s TimeSource in-process instead of over the middleware.

        Uses rclpy's TimeSource internals (``Node._time_source``, ``TimeSource._clock_sub``,
        ``TimeSource.clock_callback``; rclpy 9.1.2, pinned; test_container checks them).
        """
        source = node._time_source
        if source._clock_sub is None:   # use_sim_time false: the node keeps its own clock
            return
        node.destroy_subscription(source._clock_sub)
        source._clock_sub = None
        sub = LocalSubscription(node, Clock, CLOCK_TOPIC, source.clock_callback,
                                QoSProfile(depth=1))
        self.subscriptions.append(sub)
        self._connect_subscription(sub, published)   # local: the container publishes it

    # --- running ------------------------------------------------------------------------------

    def drain(self) -> None:
        """Hand every queued message to its callback, first in first out (also new ones)."""
        while self.queue:
            self.deliver_queued()

    def deliver_queued(self) -> None:
        """Hand over the messages queued now; what their callbacks publish waits a round.

        Bounded so that the executor runs between two rounds: in lockstep the chain
        plant -> guidance -> controller -> plant would otherwise run the whole scenario
        inside one call, and no timer (watchdogs, diagnostics, the plant's signal poll) nor
        middleware message (an outside publisher, a parameter service) would run.
        """
        queue = self.queue
        popleft = queue.popleft
        for _ in range(len(queue)):
            if not queue:       # a callback destroyed a subscription (remove)
                break
            callback, msg = popleft()
            self.delivered += 1
            try:
                callback(msg)
            except Exception:
                self.failed_in = _callback_name(callback, msg)
                raise

    def spin_once(self, executor: Executor, timeout_sec: float) -> None:
        """Run one round: queued messages, and the executor's ready work at least every slice.

        With messages queued the executor takes what is ready (no wait) once
        :data:`EXECUTOR_SLICE` has passed since its last turn (an executor turn costs more
        than a lockstep step's deliveries: docs/performance.md); with none queued it waits
        up to ``timeout_sec`` for a timer or a middleware message.
        """
        if self.queue:
            self.deliver_queued()
            now = time.monotonic()
            if now - self.executor_turn < EXECUTOR_SLICE:
                return
            self.executor_turn = now
            executor.spin_once(timeout_sec=0.0)
        else:
            executor.spin_once(timeout_sec=timeout_sec)
            self.executor_turn = time.monotonic()

    def summary(self) -> str:
        """One line: messages handed over in-process, and published to outside subscribers."""
        counts: dict[str, list[int]] = {}
        for pub in self.publishers:
            total = counts.setdefault(pub.topic_name, [0, 0])
            total[0] += pub.published
            total[1] += pub.published_dds
        topics = ', '.join(f'{topic} {n} ({dds} outside)' for topic, (n, dds)
                           in sorted(counts.items()))
        return (f'in-process: {self.delivered} deliveries; published: {topics}')

    def local_subscriber_count(self, topic_name: str) -> int:
        """Count the container's in-process subscriptions to ``topic_name``."""
        return sum(1 for sub in self.subscriptions if sub.local and sub.topic_name == topic_name)

    def outside_publishers(self, node: Node) -> dict[str, int]:
        """Count, per topic served in-process, its publishers outside the container."""
        inside: dict[str, int] = {}
        for pub in self.publishers:
            inside[pub.topic_name] = inside.get(pub.topic_name, 0) + 1
        counts = {topic: node.count_publishers(topic) for topic in sorted(self.local_topics)}
        return {topic: count - inside.get(topic, 0) for topic, count in counts.items()
                if count > inside.get(topic, 0)}

    def check_outside_publishers(self, node: Node) -> None:
        """Log one ERROR per topic served in-process that also has a publisher outside."""
        for topic, count in self.outside_publishers(node).items():
            if topic in self.reported:
                continue
            self.reported.add(topic)
            node.get_logger().error(
                f'{topic} has {count} publisher(s) outside this container; the container '
                f'serves {topic} in-process and does not hear them (two sources of one '
                'topic: run that node in its own process, or stop the other publisher)')
