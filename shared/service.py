"""What every service process shares: logging and stop signals (:mod:`shared.process`),
metrics reporting, and waiting for the env's description (which every service but the
env needs first)."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

from shared.bus import open_bus
from shared.config import BusConfig
from shared.description import EnvSpec
from shared.messages import Description
from shared.messages import Metrics as MetricsMessage
from shared.metrics import Metrics, metrics_file_name, write_json_atomic
from shared.process import StopFlag, setup_logging


class ServiceRuntime:
    """Opens the bus, reports metrics every ``interval_s`` to the bus and the run dir."""

    def __init__(self, service: str, service_id: str, run: str, bus_config: BusConfig,
                 run_dir: str | None, interval_s: float = 1.0) -> None:
        self.service = service
        self.service_id = service_id
        self.log = setup_logging(f"{service}[{service_id}]")
        self.stop = StopFlag()
        self.stop.install()
        self.metrics = Metrics()
        self.run_dir = Path(run_dir) if run_dir else None
        self.metrics_path = (
            self.run_dir / "metrics" / metrics_file_name(service, service_id)
            if self.run_dir else None
        )
        self._restore_metrics()
        self.bus = open_bus(bus_config, run, service, self.metrics)
        self.bus.liveliness(service, service_id)
        self._metrics_pub = self.bus.publisher(self.bus.keys.metrics(service, service_id))
        self._interval = interval_s
        self.extra_metrics: list[Any] = []
        self._reporter = threading.Thread(target=self._report_loop, daemon=True)
        self._reporter.start()

    def state_dir(self) -> Path | None:
        if self.run_dir is None:
            return None
        path = self.run_dir / "state" / f"{self.service}-{self.service_id}"
        path.mkdir(parents=True, exist_ok=True)
        return path

    def _restore_metrics(self) -> None:
        # Counters continue across restarts, so a run's totals stay true.
        if self.metrics_path is None or not self.metrics_path.exists():
            return
        try:
            import json

            saved = json.loads(self.metrics_path.read_text())
            self.metrics.restore(saved.get("_state", {}))
        except (OSError, ValueError):
            self.log.warning("could not read %s; counting from zero", self.metrics_path)

    def report(self) -> None:
        for hook in self.extra_metrics:
            hook()
        values = self.metrics.snapshot()
        if self.metrics_path is not None:
            write_json_atomic(self.metrics_path, {**values, "_state": self.metrics.state(),
                                                  "_written": time.time()})
        self._metrics_pub.put(
            MetricsMessage(run=self.bus.run, service=self.service, id=self.service_id,
                           values=_plain(values))
        )

    def _report_loop(self) -> None:
        while not self.stop.wait(self._interval):
            try:
                self.report()
            except Exception:  # noqa: BLE001 - reporting must never kill a service
                self.log.exception("metrics report failed")

    def close(self) -> None:
        self.stop.event.set()
        self._reporter.join(timeout=2.0)
        try:
            # Stop the inputs first so the final figures are the final ones.
            self.bus.undeclare_subscribers()
            self.report()
        finally:
            self.bus.close()


def fetch_description(rt: ServiceRuntime, env_id: str, timeout_s: float = 60.0) -> EnvSpec | None:
    """Ask the env for its description until it answers (or we are stopped)."""
    give_up = time.monotonic() + timeout_s
    while not rt.stop.is_set() and time.monotonic() < give_up:
        replies = rt.bus.get(rt.bus.keys.env_description(env_id), Description, timeout_s=1.0)
        if replies:
            return replies[0].spec
        rt.stop.wait(0.2)
    return None


def _plain(values: Any) -> Any:
    if isinstance(values, dict):
        return {str(k): _plain(v) for k, v in values.items()}
    if isinstance(values, (list, tuple)):
        return [_plain(v) for v in values]
    return values
