"""Server settings: one dataclass, filled from `serve` flags, read through a dependency.

Nothing here is read at import time; `create_app(settings)` takes an instance, and handlers get it
through `viewer.deps.SettingsDep`, which tests may override.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

DEFAULT_PORT = 8765


@dataclass(frozen=True)
class Settings:
    """Where the data is and where the server listens.

    The Rerun and viser ports follow the API port unless given: web viewer `port + 1`, Rerun
    gRPC `port + 2`, viser `port + 3`, so two servers started with `--port 8765` and
    `--port 8775` never collide.
    """

    workspace: Path
    host: str = "127.0.0.1"  # loopback only unless asked: the API can start jobs
    port: int = DEFAULT_PORT
    viser_port: int | None = None
    rerun: bool = True
    viser: bool = True
    max_training_jobs: int = 1  # one CPU-heavy job at a time on a small machine; the rest queue
    max_export_jobs: int = 2
    max_queued_jobs: int = 32  # jobs waiting to start; POST /jobs beyond answers 429
    predict_batch: int = 64  # moments per forward pass for a whole run (at most the chunk, 16)
    device: str = "auto"  # where the live model runs: auto (cuda when present), cpu, cuda, cuda:1
    max_body_bytes: int = 1 << 20  # a request body; the largest the page sends is a few KB
    int8: bool = True  # predict through onnxruntime int8 where a model's int8 file passes its gate
    int8_loss_rel: float = 0.02  # the gate: each mode's validation loss within 2 % of fp32's
    int8_max_abs: float = 0.01  # ... and the 10th steer/motor within 0.01 on 99 % of moments

    def __post_init__(self) -> None:
        for name in ("port", "viser_port"):
            value = getattr(self, name)
            if value is not None and not 0 <= value <= 65535:
                raise ValueError(f"{name} must be in 0..65535, not {value}")
        if self.max_training_jobs < 1 or self.max_export_jobs < 1:
            raise ValueError("max_training_jobs and max_export_jobs must be at least 1")
        if self.max_queued_jobs < 1:
            raise ValueError(f"max_queued_jobs must be at least 1, not {self.max_queued_jobs}")
        if self.max_body_bytes < 1:
            raise ValueError(f"max_body_bytes must be at least 1, not {self.max_body_bytes}")
        if not (self.int8_loss_rel >= 0 and self.int8_max_abs >= 0):
            raise ValueError(f"int8_loss_rel and int8_max_abs must be >= 0, not "
                             f"{self.int8_loss_rel} and {self.int8_max_abs}")
        if self.predict_batch < 1:
            raise ValueError(f"predict_batch must be at least 1, not {self.predict_batch}")

    def follow_port(self, offset: int, given: int | None) -> int:
        """A viewer port: the one given, else the API port + offset (0 stays 0: pick a free one)."""
        if given is not None:
            return given
        return 0 if self.port == 0 else self.port + offset

    @property
    def viser_port_effective(self) -> int:
        return self.follow_port(3, self.viser_port)
