"""Placing trial chunks on the local devices: one device, or the batch axis sharded over all of
them with ``jax.sharding`` (Mesh + NamedSharding), so the same code runs on 1 or 8 GPUs; on a
CPU, ``threads`` host threads run chunks side by side (XLA runs one CPU program on one core)."""

from __future__ import annotations

import dataclasses
import os

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec


@dataclasses.dataclass(frozen=True)
class Placement:
    mesh: Mesh | None
    device: jax.Device | None = None
    #: chunks in flight at once, each run by its own host thread (1: one after the other)
    threads: int = 1

    def __post_init__(self):
        if self.device is None:
            object.__setattr__(self, "device", jax.local_devices()[0] if self.mesh is None else None)

    @classmethod
    def create(cls, shard: bool = True, platform: str | None = None, threads: int = 0) -> "Placement":
        """All local devices of ``platform`` (default: the default backend's). ``threads``: host
        threads running chunks side by side; 0 picks ``host_threads()`` for the platform."""
        devices = jax.local_devices(backend=platform)
        threads = threads or host_threads(devices[0].platform)
        if shard and len(devices) > 1:
            return cls(Mesh(np.array(devices), ("trials",)), threads=threads)
        return cls(None, devices[0], threads)

    @property
    def n_devices(self) -> int:
        return 1 if self.mesh is None else self.mesh.devices.size

    @property
    def platform(self) -> str:
        return (self.device if self.mesh is None else self.mesh.devices.flat[0]).platform

    def chunk_poses(self, configured: int) -> int:
        """Trial poses per chunk: ``configured`` (``evaluation.chunk_size``), or for 0 the
        platform's ``AUTO_CHUNK``."""
        return configured or AUTO_CHUNK.get(self.platform, AUTO_CHUNK_ACCELERATOR)

    def refine_trials(self, configured: int) -> int:
        """Trials per float64 re-check chunk: ``configured`` (``evaluation.refine_chunk``), or for
        0 the platform's ``AUTO_REFINE_CHUNK``, a multiple of the device count."""
        return self.round(configured or AUTO_REFINE_CHUNK.get(self.platform, AUTO_REFINE_CHUNK_ACCELERATOR))

    def round(self, chunk: int) -> int:
        """Chunk size rounded up to a multiple of the device count."""
        n = self.n_devices
        return -(-chunk // n) * n

    def shard(self, x):
        if self.mesh is None:
            return jax.device_put(x, self.device)
        return jax.device_put(x, NamedSharding(self.mesh, PartitionSpec("trials")))

    def replicate(self, tree):
        if self.mesh is None:
            return jax.device_put(tree, self.device)
        return jax.device_put(tree, NamedSharding(self.mesh, PartitionSpec()))

    def describe(self) -> str:
        dev = self.device if self.mesh is None else self.mesh.devices.flat[0]
        threads = f", {self.threads} host threads" if self.threads > 1 else ""
        return f"{self.n_devices} x {dev.device_kind} ({dev.platform}{threads})"


#: Trial poses per chunk for ``evaluation.chunk_size = 0``, by platform. An accelerator wants wide
#: chunks; on a CPU smaller ones waste less on padding (a Fig. 7 block of 20,000 single-pose
#: trials fills 24,576 slots in chunks of 8192, 65,536 in one chunk of 65536) and give every host
#: thread chunks of its own: on 2 cores, Fig. 7's chunk loops took 6.7 s at 8192 and 2 threads
#: against 21 s at 65536 and one thread, same records (results/bench/mc.json, one run).
AUTO_CHUNK = {"cpu": 8192}
AUTO_CHUNK_ACCELERATOR = 65536
#: Trials per float64 re-check chunk for ``evaluation.refine_chunk = 0``. A float32 run re-checks
#: ~2 % of its trials (Fig. 7); on a GPU a call's time is mostly the interior-point loop's
#: sequential kernels, so one wide chunk per block beats tens of narrow ones (Fig. 7 at 1e6 trials,
#: one H200: 0.69 s against 1.0 s at 1024, results/bench/mc-h200*.json); a CPU pays per lane, and
#: narrow chunks waste less on padding.
AUTO_REFINE_CHUNK = {"cpu": 1024}
AUTO_REFINE_CHUNK_ACCELERATOR = 16384


def host_threads(platform: str) -> int:
    """Chunks to run side by side by default: on a CPU backend, the cores this process may use
    (a compiled CPU program's element loops run on one core, so one chunk keeps one core busy);
    on an accelerator one, whose device already runs each chunk's program across the chip."""
    if platform != "cpu":
        return 1
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)
