"""Ray as the engine past one machine: connect to a cluster (or start a local instance), check that every node
sees the output folder, and stop only what we started.

Generation (`midas.data.ray_executor`) and evaluation (`midas.evaluate.ray_pool`) fan out over Ray and need
the same three things, so they live here, beside the other cross-cutting leaves (errors, files). Ray is an
optional extra (`midas-robot[ray]`): nothing imports it until `--executor ray` asks for it, and the local
executor, the default, needs none of this."""

from __future__ import annotations

import logging
import os
import socket
import sys
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from midas.errors import ConfigError, EnvironmentFault

EXECUTORS = ("local", "ray")
INSTALL_HINT = "pip install 'midas-robot[ray]'"


def check_executor(name: str, address: str | None = None) -> str:
    """`name` if it is an executor midas has (and an address comes only with Ray); a one-line ConfigError
    otherwise."""
    if name not in EXECUTORS:
        raise ConfigError(f"unknown executor {name!r}; expected one of {', '.join(EXECUTORS)}")
    if address and name != "ray":
        raise ConfigError(f"a Ray address ({address}) needs --executor ray")
    return name


def import_ray() -> Any:
    """The `ray` module, or a one-line ConfigError saying how to get it (it is an optional extra)."""
    try:
        import ray
    except ImportError:
        raise ConfigError(f"--executor ray needs Ray, an optional extra: {INSTALL_HINT}") from None
    return ray


def local_runtime_env() -> dict:
    """For a Ray instance started on this machine: its workers import what this process imports (an editable
    install, a test module), because they get this process's import path. A real cluster needs midas installed
    on every node instead (docs/scaling.md)."""
    return {"env_vars": {"PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}}


@contextmanager
def ray_session(address: str | None, num_cpus: int) -> Iterator[Any]:
    """Yield `ray`, connected: to the Ray already initialised in this process (a script or test that set it up
    keeps it), else to the cluster at `address` ("auto" = the one `ray start` made here), else to a new local
    instance of `num_cpus` CPUs, shut down on exit. A cluster that cannot be reached is EnvironmentFault."""
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    quiet = {"include_dashboard": False, "log_to_driver": False, "logging_level": logging.WARNING}
    try:
        if address:
            ray.init(address=address, **quiet)
        else:
            ray.init(num_cpus=max(1, num_cpus), runtime_env=local_runtime_env(), **quiet)
    except (ConnectionError, RuntimeError, ValueError) as err:
        where = f"the Ray cluster at {address}" if address else "a local Ray instance"
        raise EnvironmentFault(f"could not connect to {where}: {str(err).splitlines()[0]}") from None
    try:
        yield ray
    finally:
        ray.shutdown()


def _probe(path: str, token: str) -> tuple[str, str | None]:
    """On one node: read the driver's probe file and write an answer beside it; (host, what failed or None)."""
    host = socket.gethostname()
    try:
        if Path(path).read_text() != token:
            return host, f"reads other contents at {path}"
        Path(f"{path}.{host}.{os.getpid()}").write_text(token)
    except OSError as err:
        return host, f"cannot read and write there ({err.strerror or err})"
    return host, None


def check_shared_folder(ray: Any, root: str | os.PathLike) -> None:
    """Every live node of the cluster must see `root` at the same path, since workers write shards and episode
    records there and the driver reads them: a node that cannot is a one-line EnvironmentFault naming it,
    before any work is sent (a shard written to a node's private disk would be lost without a word)."""
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    probe = root / f".ray-probe-{uuid.uuid4().hex}"
    probe.write_text(probe.name)
    try:
        task = ray.remote(_probe)
        nodes = [n for n in ray.nodes() if n.get("Alive")]
        refs = [
            task.options(
                num_cpus=0, scheduling_strategy=NodeAffinitySchedulingStrategy(n["NodeID"], soft=False)
            ).remote(str(probe), probe.name)
            for n in nodes
        ]
        failed = [f"{host} {why}" for host, why in ray.get(refs) if why]
    finally:
        for p in root.glob(f"{probe.name}*"):
            p.unlink(missing_ok=True)
    if failed:
        raise EnvironmentFault(
            f"{root} is not shared by every Ray node: {'; '.join(failed)}; put --out on storage every node mounts "
            "at the same path (NFS, a cluster file system)"
        )
