"""Run one per-seed task over many seeds: a local process pool, or a Ray cluster.

`run_seeds(task, seeds, jobs=, ray_address=, progress=)` calls the picklable ``task(seed) -> dict``
for every seed and returns the rows in seed order. A row is JSON-able and has at least ``seed``
and ``success`` (bool). A task that raises gives the row ``{"seed", "success": False, "error"}``:
one bad seed does not end the campaign.

Where the tasks run:

- ``ray_address`` None, ``jobs`` 1: in this process, one after the other (no pickling, the
  simplest to debug);
- ``ray_address`` None, ``jobs`` > 1: a pool of ``jobs`` worker processes. A worker that dies (a
  crash, not an exception) breaks the pool; the seeds it took with it are flown again once in a
  fresh pool, then reported failed with the reason;
- ``ray_address`` given: Ray tasks of one CPU each — ``"local"`` starts a Ray on this machine
  (``jobs`` CPUs), ``"auto"`` joins the cluster this machine is a node of, ``HOST:PORT`` a
  cluster's head (GCS port, 6379 by default), ``ray://HOST:PORT`` its Ray Client server. The
  address is checked with a TCP connection first (`RAY_CONNECT_TIMEOUT_S`), so an unreachable one
  fails at once instead of hanging. The workers import the task by its module: the cluster's
  nodes need labdrone installed (the ``cluster`` extra). A Ray that this call started is shut
  down at the end; one already initialised (by the caller) is used and left running.

The simulator is seeded, so a seed's row does not depend on where it ran.
"""

from __future__ import annotations

import multiprocessing
import socket
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, ThreadPoolExecutor, as_completed, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TextIO

__all__ = ["RAY_CONNECT_TIMEOUT_S", "CampaignError", "Progress", "error_row", "parse_seed_list", "run_seeds"]

RAY_CONNECT_TIMEOUT_S = 3.0
"""How long the TCP check of a Ray address waits (s) before calling it unreachable."""


class CampaignError(ValueError):
    """Bad campaign input (seeds, jobs, a Ray address or Ray missing); the message says which."""


def error_row(seed: int, exc: BaseException | str) -> dict[str, Any]:
    """The row of a seed whose task did not return one: failed, with the error text."""
    text = exc if isinstance(exc, str) else f"{type(exc).__name__}: {exc}"
    return {"seed": int(seed), "success": False, "error": text}


def _call(task: Callable[[int], dict], seed: int) -> dict[str, Any]:
    """``task(seed)`` as a checked row; an exception or a malformed row becomes `error_row`."""
    try:
        row = task(seed)
    except Exception as exc:  # noqa: BLE001 — one seed's failure is that seed's row, whatever it is
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" (at {tb[-1].filename}:{tb[-1].lineno})" if tb else ""
        return error_row(seed, f"{type(exc).__name__}: {exc}{where}")
    if not isinstance(row, dict):
        return error_row(seed, f"task returned {type(row).__name__}, expected a dict row")
    row = dict(row)
    row.setdefault("seed", int(seed))
    if "success" not in row:
        return {**row, **error_row(seed, "task row has no 'success' key")}
    row["success"] = bool(row["success"])
    return row


def parse_seed_list(text: str) -> list[int]:
    """Seeds from ``"3,7,200-219"`` (comma-separated integers and inclusive ranges), in that order,
    repeats dropped. Raises `CampaignError` naming the bad item."""
    seeds: list[int] = []
    for item in (part.strip() for part in text.split(",")):
        if not item:
            raise CampaignError(f"seed list {text!r}: empty item (expected e.g. 3,7,200-219)")
        lo, dash, hi = item.partition("-")
        try:
            first, last = (int(lo), int(hi)) if dash and lo else (int(item), int(item))
        except ValueError:
            raise CampaignError(f"seed list {text!r}: {item!r} is not an integer or a range A-B") from None
        if first < 0 or last < first:
            raise CampaignError(f"seed list {text!r}: {item!r} must be a non-negative seed or a range A-B with A <= B")
        seeds.extend(s for s in range(first, last + 1) if s not in seeds)
    return seeds


class Progress:
    """Seeds done / total on a text stream: a redrawn bar on a terminal, one line per seed otherwise
    (a log file or a pipe keeps every line)."""

    WIDTH = 30

    def __init__(self, stream: TextIO | None, total: int, *, label: str = "campaign") -> None:
        self.stream, self.total, self.label = stream, total, label
        self.done = self.ok = 0
        self.t0 = time.monotonic()
        self.tty = bool(stream is not None and getattr(stream, "isatty", lambda: False)())

    def update(self, row: dict[str, Any]) -> None:
        self.done += 1
        self.ok += bool(row.get("success"))
        if self.stream is None:
            return
        elapsed = time.monotonic() - self.t0
        eta = elapsed / self.done * (self.total - self.done)
        head = f"{self.label}: {self.done}/{self.total} seeds, {self.ok} ok, {elapsed:.0f} s (~{eta:.0f} s left)"
        if self.tty:
            filled = round(self.WIDTH * self.done / max(self.total, 1))
            end = "\n" if self.done == self.total else ""
            self.stream.write(f"\r[{'#' * filled}{'.' * (self.WIDTH - filled)}] {head}{end}")
        else:
            status = "ok" if row.get("success") else "FAILED " + str(row.get("error") or row.get("why") or "")
            self.stream.write(f"{head} — seed {row.get('seed')} {status}".rstrip() + "\n")
        self.stream.flush()


def run_seeds(task: Callable[[int], dict], seeds: Sequence[int], *, jobs: int = 1, ray_address: str | None = None,
              progress: TextIO | None = None) -> list[dict]:
    """``task(seed)`` for every seed, the rows in seed order (see the module docstring).

    Raises `CampaignError` for ``jobs`` < 1, a seed that is not a non-negative integer, a repeated
    seed, Ray not installed or its address unreachable.
    """
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise CampaignError(f"jobs must be an integer >= 1, got {jobs!r}")
    seeds = list(seeds)
    if any(isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds):
        raise CampaignError(f"seeds must be non-negative integers, got {seeds!r}")
    if len(set(seeds)) != len(seeds):
        raise CampaignError(f"seeds repeat: {sorted(s for s in set(seeds) if seeds.count(s) > 1)}")
    bar = Progress(progress, len(seeds))
    if ray_address is not None:
        rows = _run_ray(task, seeds, jobs, ray_address, bar)
    elif jobs == 1:
        rows = {}
        for seed in seeds:
            rows[seed] = _call(task, seed)
            bar.update(rows[seed])
    else:
        rows = _run_pool(task, seeds, jobs, bar)
    return [rows[s] for s in seeds]


def _spawn_pool(workers: int) -> ProcessPoolExecutor:
    # Spawned, not forked: a fork of a process that has run OpenCV (its thread pool) or any other
    # thread can copy a held lock into the child, which then hangs (seen: a worker stuck in
    # cv2.setNumThreads after the parent had tracked images).
    return ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"))


def _run_alone(task: Callable[[int], dict], seed: int) -> dict:
    """``task(seed)`` in a process of its own: a crash there is this seed's alone."""
    with _spawn_pool(1) as pool:
        try:
            return pool.submit(_call, task, seed).result()
        except BrokenProcessPool:
            return error_row(seed, "its worker process died (twice): a crash, not an exception")
        except Exception as exc:  # noqa: BLE001 — e.g. the task cannot be pickled
            return error_row(seed, exc)


def _run_pool(task: Callable[[int], dict], seeds: list[int], jobs: int, bar: Progress) -> dict[int, dict]:
    """The seeds in a pool of ``jobs`` processes. A worker that dies breaks the whole pool: every
    seed it had not finished is then flown again, each in a process of its own (``jobs`` at a
    time), so that only the seed that crashes fails, not the ones that shared the pool with it."""
    rows: dict[int, dict] = {}
    broken: list[int] = []
    with _spawn_pool(min(jobs, len(seeds)) or 1) as pool:
        futures = {pool.submit(_call, task, s): s for s in seeds}
        pending = set(futures)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                seed = futures[f]
                try:
                    rows[seed] = f.result()
                except BrokenProcessPool:
                    broken.append(seed)
                    continue
                except Exception as exc:  # noqa: BLE001 — e.g. the task cannot be pickled
                    rows[seed] = error_row(seed, exc)
                bar.update(rows[seed])
    if broken:
        with ThreadPoolExecutor(max_workers=jobs) as threads:
            again = {threads.submit(_run_alone, task, s): s for s in sorted(broken, key=seeds.index)}
            for f in as_completed(again):
                rows[again[f]] = f.result()
                bar.update(rows[again[f]])
    return rows


def _ray_module() -> Any:
    try:
        import ray
    except ImportError:
        raise CampaignError("Ray is not installed: pip install 'labdrone[cluster]' (or run without --ray)") from None
    return ray


def _check_reachable(address: str) -> None:
    """Fail fast on a HOST:PORT (or ray://HOST:PORT) nobody answers on."""
    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise CampaignError(f"Ray address {address!r}: expected 'local', 'auto', HOST:PORT or ray://HOST:PORT")
    try:
        with socket.create_connection((host, int(port)), timeout=RAY_CONNECT_TIMEOUT_S):
            pass
    except OSError as exc:
        raise CampaignError(f"Ray address {address!r} is unreachable ({exc})") from None


def _run_ray(task: Callable[[int], dict], seeds: list[int], jobs: int, address: str, bar: Progress) -> dict[int, dict]:
    ray = _ray_module()
    started = not ray.is_initialized()
    if started:
        if address == "local":
            kwargs: dict[str, Any] = {"num_cpus": jobs, "include_dashboard": False}
        else:
            if address != "auto":
                _check_reachable(address)
            kwargs = {"address": address}
        try:
            ray.init(**kwargs, log_to_driver=False, configure_logging=False)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            raise CampaignError(f"Ray at {address!r}: {exc}") from None
    try:
        remote = ray.remote(num_cpus=1, max_retries=1)(_call)
        refs = {remote.remote(task, s): s for s in seeds}
        rows: dict[int, dict] = {}
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                seed = refs[ref]
                try:
                    rows[seed] = ray.get(ref)
                except Exception as exc:  # noqa: BLE001 — a worker that died, an unpicklable task
                    rows[seed] = error_row(seed, exc)
                bar.update(rows[seed])
        return rows
    finally:
        if started:
            ray.shutdown()
