"""Typed, validated pub/sub on top of a zenoh session.

Every incoming payload passes: msgpack decode -> envelope checks (schema version, kind,
run) -> pydantic model -> an optional context check (state length, action range). A
failure at any stage is counted as ``rejected.<reason>`` in the service's metrics,
logged at a limited rate and dropped; a handler's own exception is counted too. No
callback ever raises into zenoh.

zenoh stays inside this module and shared/session.py: callers name what they want
(``realtime=True``, ``drop_when_congested=False``) and get messages or bytes, never zenoh
types.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any, TypeVar
from urllib.parse import parse_qsl

import zenoh
from pydantic import ValidationError

from shared.codec import DecodeError, decode, encode
from shared.config import BusConfig
from shared.keys import Keys
from shared.messages import SCHEMA_VERSION, Message
from shared.metrics import Metrics
from shared.ratelog import RateLimitedLog
from shared.session import open_session

M = TypeVar("M", bound=Message)
ContextCheck = Callable[[Any], str | None]

log = logging.getLogger("rtmba.bus")


class Rejected(Exception):
    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason
        self.detail = detail


def parse_message(
    payload: bytes, msg_type: type[M], run: str, check: ContextCheck | None = None
) -> M:
    """Bytes -> validated message, or :class:`Rejected` with a reason to count."""
    try:
        data = decode(payload)
    except DecodeError as exc:
        raise Rejected(exc.reason, exc.detail) from None
    if not isinstance(data, dict):
        raise Rejected("wrong_kind", f"payload is a {type(data).__name__}, not a map")
    # Type first, then value: a field may hold anything, even an array.
    v, kind, msg_run = data.get("v"), data.get("kind"), data.get("run")
    if type(v) is not int or v != SCHEMA_VERSION:
        raise Rejected("wrong_schema_version", f"v={_short(v)}, expected {SCHEMA_VERSION}")
    if not isinstance(kind, str) or kind != msg_type.KIND:
        raise Rejected("wrong_kind", f"kind={_short(kind)}, expected {msg_type.KIND!r}")
    if not isinstance(msg_run, str) or msg_run != run:
        raise Rejected("wrong_run", f"run={_short(msg_run)}, this is run {run!r}")
    try:
        msg = msg_type.model_validate(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise Rejected("invalid", f"{where}: {first['msg']}") from None
    if check is not None:
        problem = check(msg)
        if problem is not None:
            reason, _, detail = problem.partition(":")
            raise Rejected(reason.strip(), detail.strip() or problem)
    return msg


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def open_bus(config: BusConfig, run: str, name: str, metrics: Metrics | None = None) -> Bus:
    """A :class:`Bus` on a new session (see :func:`shared.session.open_session`), counting
    into ``metrics`` (a fresh :class:`Metrics` when None)."""
    return Bus(open_session(config), run, metrics if metrics is not None else Metrics(), name)


class Bus:
    """One service's view of the bus: its run's keys, its metrics, its session."""

    def __init__(self, session: zenoh.Session, run: str, metrics: Metrics, name: str) -> None:
        self.session = session
        self.keys = Keys(run)
        self.run = run
        self.metrics = metrics
        self.name = name
        self._ratelog = RateLimitedLog(logging.getLogger(f"rtmba.{name}"))
        self._handles: list[Any] = []
        self._subscribers: list[Any] = []
        self._lock = threading.Lock()

    # -- outgoing ---------------------------------------------------------------------

    def publisher(self, key: str, *, drop_when_congested: bool = True,
                  realtime: bool = False) -> Publisher:
        """A publisher on ``key``. ``drop_when_congested``: when the link is congested a
        message is dropped (a newer one follows) rather than blocking the caller; False for
        messages that must all arrive. ``realtime``: sent ahead of all other traffic, for
        what a control loop waits on (the actor's actions)."""
        congestion = (
            zenoh.CongestionControl.DROP if drop_when_congested else zenoh.CongestionControl.BLOCK
        )
        kwargs: dict[str, Any] = {"congestion_control": congestion}
        if realtime:
            kwargs["priority"] = zenoh.Priority.REAL_TIME
        pub = self.session.declare_publisher(key, **kwargs)
        self._handles.append(pub)
        return Publisher(pub, self.metrics)

    # -- incoming ---------------------------------------------------------------------

    def reject(self, reason: str, detail: str, key: str) -> None:
        self.metrics.inc(f"rejected.{reason}")
        self.metrics.inc("rejected.total")
        self._ratelog.warning(f"rejected {reason}", f"{detail} (on {key})")

    def subscribe(self, key: str, msg_type: type[M], handler: Callable[[M], None],
                  check: ContextCheck | None = None) -> None:
        def on_sample(sample: zenoh.Sample) -> None:
            started = time.perf_counter()
            try:
                handle(sample)
            finally:
                # How long a callback holds its thread (and mostly the GIL) per message.
                self.metrics.observe(f"callback_ms.{msg_type.KIND}",
                                     (time.perf_counter() - started) * 1e3)

        def handle(sample: zenoh.Sample) -> None:
            skey = str(sample.key_expr)
            msg = self.accept(sample.payload.to_bytes(), skey, msg_type, check)
            if msg is None:
                return
            try:
                handler(msg)
            except Exception as exc:  # noqa: BLE001
                self.metrics.inc("handler_errors")
                self._ratelog.warning("handler error", f"{type(exc).__name__}: {exc} ({skey})")
                log.debug("handler error", exc_info=True)

        sub = self.session.declare_subscriber(key, on_sample)
        self._handles.append(sub)
        self._subscribers.append(sub)

    def accept(self, payload: bytes, key: str, msg_type: type[M],
               check: ContextCheck | None = None) -> M | None:
        """``payload`` (a sample on ``key``) as a validated message, or None with the
        rejection counted and logged."""
        try:
            return parse_message(payload, msg_type, self.run, check)
        except Rejected as exc:
            self.reject(exc.reason, exc.detail, key)
        except Exception as exc:  # noqa: BLE001 - never raise into zenoh
            self.reject("malformed", repr(exc), key)
        return None

    def subscribe_encoded(self, key: str, handler: Callable[[bytes, str], None]) -> None:
        """``handler(payload, key)`` with every sample's bytes, for a consumer that queues
        messages and validates each with :meth:`accept` when it takes it: held encoded, a
        backlog of experiences takes about a seventh of the memory it would decoded. Its
        exceptions are counted as ``handler_errors``, never raised into zenoh."""

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                handler(sample.payload.to_bytes(), str(sample.key_expr))
            except Exception as exc:  # noqa: BLE001 - never raise into zenoh
                self.metrics.inc("handler_errors")
                self._ratelog.warning("handler error", f"{type(exc).__name__}: {exc} ({key})")

        sub = self.session.declare_subscriber(key, on_sample)
        self._handles.append(sub)
        self._subscribers.append(sub)

    def subscribe_bytes(self, key: str, handler: Callable[[bytes], None]) -> None:
        """``handler(payload)`` with the raw bytes of every sample on ``key``, unvalidated:
        for probes that measure what crosses the wire. Its exceptions are counted as
        ``handler_errors``, never raised into zenoh."""
        self.subscribe_encoded(key, lambda payload, _sample_key: handler(payload))

    def queryable(self, key: str,
                  handler: Callable[[dict[str, str]], Sequence[Message | dict[str, Any]]]
                  ) -> None:
        """``handler(parameters)`` returns the messages to reply with (or their wire
        forms)."""

        def on_query(query: zenoh.Query) -> None:
            try:
                params = dict(parse_qsl(str(query.parameters).replace(";", "&")))
                for msg in handler(params):
                    query.reply(query.key_expr, encode_message(msg))
            except Exception as exc:  # noqa: BLE001
                self.metrics.inc("query_errors")
                self._ratelog.warning("query error", f"{type(exc).__name__}: {exc}")

        q = self.session.declare_queryable(key, on_query)
        self._handles.append(q)

    def get(self, selector: str, msg_type: type[M], timeout_s: float = 2.0,
            check: ContextCheck | None = None) -> list[M]:
        """Query and validate the replies; bad replies are counted and dropped."""
        out: list[M] = []
        try:
            replies = self.session.get(selector, timeout=timeout_s)
            for reply in replies:
                if reply.ok is None:
                    continue
                try:
                    out.append(
                        parse_message(reply.ok.payload.to_bytes(), msg_type, self.run, check)
                    )
                except Rejected as exc:
                    self.reject(exc.reason, exc.detail, selector)
        except zenoh.ZError as exc:
            self._ratelog.warning("query failed", f"{selector}: {exc}")
        return out

    def get_bytes(self, selector: str, timeout_s: float = 2.0) -> list[bytes]:
        """The raw payloads of the replies to a query, unvalidated (see
        :meth:`subscribe_bytes`); error replies are skipped."""
        try:
            return [reply.ok.payload.to_bytes()
                    for reply in self.session.get(selector, timeout=timeout_s)
                    if reply.ok is not None]
        except zenoh.ZError as exc:
            self._ratelog.warning("query failed", f"{selector}: {exc}")
            return []

    def liveliness(self, service: str, service_id: str) -> None:
        token = self.session.liveliness().declare_token(self.keys.health(service, service_id))
        self._handles.append(token)

    def undeclare_subscribers(self) -> None:
        for sub in self._subscribers:
            try:
                sub.undeclare()
            except Exception:  # noqa: BLE001 - closing is best effort
                pass
            if sub in self._handles:
                self._handles.remove(sub)
        self._subscribers.clear()

    def close(self) -> None:
        for h in reversed(self._handles):
            try:
                h.undeclare()
            except Exception:  # noqa: BLE001 - closing is best effort
                pass
        self._handles.clear()
        try:
            self.session.close()
        except Exception:  # noqa: BLE001
            pass


def encode_message(msg: Message | dict[str, Any]) -> bytes:
    """The payload of a message, or of its wire form already built
    (``shared.messages.*_wire``)."""
    return encode(msg if isinstance(msg, dict) else msg.model_dump())


class Publisher:
    def __init__(self, pub: zenoh.Publisher, metrics: Metrics) -> None:
        self._pub = pub
        self._metrics = metrics

    def put(self, msg: Message | dict[str, Any]) -> None:
        started = time.perf_counter()
        try:
            self._pub.put(encode_message(msg))
            self._metrics.observe("put_ms", (time.perf_counter() - started) * 1e3)
        except zenoh.ZError:
            # The bus is down (router restarting); the caller's own logic recovers.
            self._metrics.inc("publish_errors")
