"""The input boundary of every node: decode, check, order, count and log each message.

One :class:`Input` per subscribed stream. :meth:`Input.accept` runs the stream's checked
decoder (``conversions.checked_state``, ``checked_tau``, ``checked_disturbance``,
``checked_path_error``: frame ids, finite values, unit quaternion, plausibility envelope),
then the stream's :class:`~auv_nacfb.core.safety.StampGate` (backwards, duplicate with
other content, too far in the future of the node clock). A refused message returns None:
it never reaches the core. Each refusal is counted by cause in the node's shared
:class:`~auv_nacfb.core.safety.RefusalLog` (its diagnostics show the counts) and logged as
one WARN line naming the topic, the field, the value and the limit, at most once per cause
per ``safety.log_throttle`` seconds.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, NamedTuple

from rclpy.node import Node

from auv_nacfb.contract import Contract
from auv_nacfb.core.safety import RefusalLog, Refused, SafetySettings, StampGate
from auv_nacfb.ros import conversions as conv


class Accepted(NamedTuple):
    """A message that passed the boundary."""

    ns: int          # its stamp, ns
    value: Any       # the decoded value (state list, tau list, (t, PathErrors), ...)
    repeat: bool     # the last accepted stamp again, with the same content


def _header_ns(msg: Any, _value: Any) -> int:
    return conv.ns_from_stamp(msg.header.stamp)


def _path_error_ns(_msg: Any, value: Any) -> int:
    return round(value[0] * conv.NS_PER_S)


#: The last odometry checked in this process: (message, check token, state). In a
#: component_container the guidance, the controller and the disturbance generator receive
#: the same odometry object (auv_nacfb.ros.intra); the check then runs once for the three,
#: when their checks are the same (equal safety settings and odom frame ids: one token).
_last_state: list = [None, None, None]
_check_tokens: dict = {}


def _state_checker(settings: SafetySettings, contract: Contract | None
                   ) -> Callable[[Any], list[float]]:
    """Return ``msg -> conv.checked_state(msg, settings, contract)``, once per message."""
    spec = conv.topic('odom', contract)
    token = _check_tokens.setdefault((settings, spec.frame_id, spec.child_frame_id),
                                     len(_check_tokens))

    def checked(msg: Any) -> list[float]:
        last = _last_state
        if msg is last[0] and token == last[1]:
            return list(last[2])
        state = conv.checked_state(msg, settings, contract)
        last[:] = (msg, token, tuple(state))
        return state
    return checked


class Input:
    """Boundary of one input stream of a node (contract topic ``key``).

    Parameters
    ----------
    node : rclpy.node.Node
        The node (its logger and clock).
    key : str
        Contract topic key (``'odom'``, ``'wrench_cmd'``, ``'disturbance'``,
        ``'path_error'``, ``'wrench_applied'``).
    settings : SafetySettings
        The node's ``safety`` section.
    refusals : RefusalLog
        Shared by the node's inputs: its diagnostics counters.
    check_future : bool
        Refuse stamps ahead of the node clock by more than ``safety.future_tolerance``
        (off for lockstep stamps, which count simulated time from 0).
    contract : Contract, optional
        The vehicle's contract (:func:`~auv_nacfb.ros.conversions.node_contract`): the
        expected frame ids (with the vehicle's frame prefix) and the name in log lines.
    """

    def __init__(self, node: Node, key: str, settings: SafetySettings, refusals: RefusalLog,
                 check_future: bool = True, contract: Contract | None = None) -> None:
        self.node = node
        self.key = key
        self.contract = contract
        self.name = conv.topic(key, contract).name
        self.refusals = refusals
        self.check_future = check_future
        self.gate = StampGate(round(settings.future_tolerance * conv.NS_PER_S))
        self.decode, self.stamp = self._decoder(key, settings, contract)
        self.last_accepted = None   # time.monotonic() of the last accepted message

    @staticmethod
    def _decoder(key: str, settings: SafetySettings, contract: Contract | None
                 ) -> tuple[Callable[[Any], Any], Callable[[Any, Any], int]]:
        if key == 'odom':
            return _state_checker(settings, contract), _header_ns
        if key in ('wrench_cmd', 'wrench_applied'):
            return (lambda msg: conv.checked_tau(msg, key, contract)), _header_ns
        if key == 'disturbance':
            return (lambda msg: conv.checked_disturbance(msg, contract)), _header_ns
        if key == 'path_error':
            return conv.checked_path_error, _path_error_ns
        raise ValueError(f'no boundary check for contract topic {key!r}')

    def accept(self, msg: Any) -> Accepted | None:
        """Return the checked message, or None (counted and, throttled, logged)."""
        try:
            value = self.decode(msg)
            ns = self.stamp(msg, value)
            now = self.node.get_clock().now().nanoseconds if self.check_future else None
            new = self.gate.check(ns, tuple(value) if isinstance(value, list) else value, now)
        except Refused as refusal:
            self.refuse(refusal)
            return None
        self.last_accepted = time.monotonic()
        return Accepted(ns, value, not new)

    def refuse(self, refusal: Refused) -> None:
        """Count ``refusal``; log it unless its cause was logged within the throttle."""
        if self.refusals.add(refusal, time.monotonic(), self.key):
            count = self.refusals.counts[refusal.cause]
            self.node.get_logger().warning(
                f'{self.name}: refused ({refusal.cause}, {count} so far): {refusal}')
