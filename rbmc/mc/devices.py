"""Placing trial chunks on the local devices: one device, or the batch axis sharded over all of
them with ``jax.sharding`` (Mesh + NamedSharding), so the same code runs on 1 or 8 GPUs."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec


@dataclasses.dataclass(frozen=True)
class Placement:
    mesh: Mesh | None
    device: jax.Device | None = None

    def __post_init__(self):
        if self.device is None:
            object.__setattr__(self, "device", jax.local_devices()[0] if self.mesh is None else None)

    @classmethod
    def create(cls, shard: bool = True, platform: str | None = None) -> "Placement":
        """All local devices of ``platform`` (default: the default backend's)."""
        devices = jax.local_devices(backend=platform)
        if shard and len(devices) > 1:
            return cls(Mesh(np.array(devices), ("trials",)))
        return cls(None, devices[0])

    @property
    def n_devices(self) -> int:
        return 1 if self.mesh is None else self.mesh.devices.size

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
        return f"{self.n_devices} x {dev.device_kind} ({dev.platform})"
