"""Resumable, deterministic Monte Carlo campaigns.

A campaign is a list of JSON specs (each with a unique string ``"key"``) and a picklable
``trial_fn(spec) -> dict``, run in-process, on a process pool or on a Dask cluster. Each
finished trial is appended to a JSON-lines file at once; a restart skips the keys in it.
All randomness comes from the spec (:func:`trial_seeds`, :func:`rng_for`), so the numbers
do not depend on the worker count or on interruptions.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import dataclasses
import json
import multiprocessing as mp
import os
import pathlib
import pickle
import signal
import sys
import traceback
import warnings

import numpy as np

from ..exceptions import InputError, SuperrError
from ..warnings import SuperrWarning
from .files import (
    CampaignFileError,
    CampaignMismatchError,
    _load,
    check_folder,
    check_results_path,
    load_results,
)

__all__ = ["CampaignFileError", "CampaignMismatchError", "TrialError", "check_folder",
           "check_results_path", "load_results", "rng_for", "run_campaign", "to_jsonable",
           "trial_seeds"]


class TrialError(SuperrError):
    """A campaign that needs every trial (the toy's rollout chunks) had one fail."""


def trial_seeds(seed, n: int) -> list[int]:
    """``n`` independent, stable 63-bit seeds spawned from ``np.random.SeedSequence(seed)``
    (``seed`` an int or a ``SeedSequence``, e.g. one child of a campaign's sequence; it is
    not advanced: the same ``seed`` always gives the same seeds)."""
    if isinstance(seed, np.random.SeedSequence):
        seq = np.random.SeedSequence(seed.entropy, spawn_key=seed.spawn_key,
                                     pool_size=seed.pool_size)
    else:
        seq = np.random.SeedSequence(seed)
    return [int(s.generate_state(1, np.uint64)[0] >> np.uint64(1))
            for s in seq.spawn(int(n))]


def rng_for(spec: dict) -> np.random.Generator:
    """The generator of one trial: ``np.random.default_rng(spec["seed"])``."""
    if not isinstance(spec, dict) or "seed" not in spec:
        raise InputError("spec", "a dict with a 'seed' entry", repr(spec)[:80])
    return np.random.default_rng(spec["seed"])


def to_jsonable(obj, _path: str = "result"):
    """Convert numpy scalars/arrays, tuples, sets, paths and dataclasses to JSON types.

    Raises ``TypeError`` naming where (``result['x'][2]``) an unconvertible object sits.
    """
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item(), _path)
    if obj is None or isinstance(obj, (bool, str, int, float)):
        return obj
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist(), _path)
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            k = k.item() if isinstance(k, np.generic) else k
            if not isinstance(k, (str, int, float, bool)) and k is not None:
                raise TypeError(f"{_path}: dict key {k!r} is not a str/number")
            out[k if isinstance(k, str) else json.dumps(k)] = to_jsonable(v, f"{_path}[{k!r}]")
        return out
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v, f"{_path}[{i}]") for i, v in enumerate(obj)]
    if isinstance(obj, (set, frozenset)):
        return to_jsonable(sorted(obj, key=repr), _path)
    if isinstance(obj, pathlib.PurePath):
        return str(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return to_jsonable(dataclasses.asdict(obj), _path)
    raise TypeError(f"{_path}: {type(obj).__name__} is not JSON-serialisable")


def _dumps(obj, sort_keys: bool = False) -> str:
    return json.dumps(obj, separators=(",", ":"), sort_keys=sort_keys)


def _run_trial(trial_fn, spec: dict) -> dict:
    """Run one trial (in a worker); an exception becomes ``{"error", "traceback"}``."""
    try:
        result = to_jsonable(trial_fn(spec))
        if not isinstance(result, dict):
            raise TypeError(f"trial_fn must return a dict, got {type(result).__name__}")
        return result
    except Exception as exc:  # noqa: BLE001 - one trial never kills the campaign
        return {"error": repr(exc), "traceback": traceback.format_exc()}


def _worker_init() -> None:  # pragma: no cover - runs in pool workers
    """Die with the parent (Linux): a SIGKILLed campaign leaves no orphan workers."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(Exception):
            import ctypes

            ctypes.CDLL("libc.so.6").prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG


#: spec entries that say where a trial writes, not what it computes: not part of its identity
LOCAL_KEYS = ("out",)


def _identity(spec: dict) -> str:
    return _dumps({k: v for k, v in spec.items() if k not in LOCAL_KEYS}, True)


def _normalise(specs) -> dict[str, dict]:
    """Specs JSON round-tripped, by key (keys unique strings)."""
    by_key: dict[str, dict] = {}
    for i, spec in enumerate(specs):
        try:
            spec = json.loads(_dumps(to_jsonable(spec, f"specs[{i}]")))
        except TypeError as exc:
            raise InputError(f"specs[{i}]", "a JSON-serialisable dict", str(exc)) from None
        if not isinstance(spec, dict) or not isinstance(spec.get("key"), str):
            raise InputError(f"specs[{i}]", "a dict with a string 'key'", repr(spec)[:80])
        if spec["key"] in by_key:
            raise InputError("specs", "unique 'key' values", f"{spec['key']!r} more than once")
        by_key[spec["key"]] = spec
    return by_key


def _finished(path, by_key, rerun_errors=False, check=None) -> dict[str, dict]:
    """Records already in the results file for these specs (another campaign's: an error;
    a result ``check`` refuses: an error naming its line; with ``rerun_errors``, errored
    ones are dropped from the file so that they run again)."""
    if path is None:
        return {}
    lines: dict = {}
    done = _load(path, lines=lines)
    for key, rec in done.items():
        if key in by_key and _identity(rec["spec"]) != _identity(by_key[key]):
            raise CampaignMismatchError(
                f"{path} belongs to a different campaign: key {key!r} was recorded with spec "
                f"{_dumps(rec['spec'])[:200]} but is now {_dumps(by_key[key])[:200]}; "
                "use another results_path or delete the file")
    errored = {k for k, r in done.items() if k in by_key and "error" in r["result"]}
    for key in sorted(set(done).intersection(by_key) - errored, key=lines.get):
        why = check(by_key[key], done[key]["result"]) if check is not None else None
        if why is not None:
            raise CampaignFileError(
                f"{path}, line {lines[key]}: trial {key!r} has a malformed result ({why}); "
                "delete that line (or the file) and rerun to run the trial again")
    if rerun_errors and errored:
        warnings.warn(f"{path}: rerunning {len(errored)} trial(s) recorded with an error "
                      f"(first {min(errored, key=lines.get)!r}: "
                      f"{done[min(errored, key=lines.get)]['result']['error'][:120]})",
                      SuperrWarning, stacklevel=3)
        done = _load(path, drop=errored)
    return {k: done[k] for k in by_key if k in done}


def run_campaign(trial_fn, specs, results_path=None, *, workers=None, scheduler=None,
                 progress=True, desc="trials", rerun_errors=False, check=None) -> list[dict]:
    """Run ``trial_fn`` on every spec, resumably; return the records ordered as ``specs``.

    Parameters
    ----------
    trial_fn : callable
        Picklable top-level ``trial_fn(spec) -> dict``. It receives the spec as recorded
        (JSON round-tripped) and must draw its randomness from it (:func:`rng_for`). Its
        result goes through :func:`to_jsonable`. A trial that raises is *recorded* as
        ``{"error": repr(exc), "traceback": ...}`` (so is, on Dask, one that keeps killing
        its worker) and the campaign goes on; it is not rerun on resume (delete its line).
    specs : iterable of dict
        JSON-serialisable specs with a unique string ``"key"``.
    results_path : path-like, optional
        JSON-lines file, one ``{"key", "spec", "result"}`` record per finished trial,
        flushed and fsync'ed as each finishes. Keys already in it are skipped; lines that
        are not records are reported and dropped (their trials rerun). A spec's identity
        leaves out :data:`LOCAL_KEYS` (where trials write), so a moved folder still resumes.
        ``None`` keeps everything in memory.
    workers : int, optional
        Local processes (default ``os.cpu_count()``); 1 runs in-process, without a pool.
    scheduler : str or distributed.Client, optional
        ``"tcp://host:port"`` (or a Client / cluster) of a Dask cluster to run on instead.
    progress, desc : bool, str
        Show a tqdm bar labelled ``desc``; trials already in the file are its start count,
        announced on stderr as ``resumed N finished trials from FILE``.
    rerun_errors : bool
        Run again the trials that the file records with an error (their lines are dropped,
        with a warning), instead of keeping them.
    check : callable, optional
        ``check(spec, result) -> None or str``: why a result read back from the file is
        malformed (a :class:`CampaignFileError` naming the file and line), or None.

    Returns
    -------
    list of dict
        One record ``{"key", "spec", "result"}`` per spec, in the order of ``specs``.

    Raises
    ------
    InputError
        Bad specs or ``workers``, or an unpicklable ``trial_fn`` for a pool.
    CampaignFileError
        ``results_path`` is a directory, cannot be read or written, or holds a result that
        ``check`` refuses.
    CampaignMismatchError
        ``results_path`` holds a key with a different spec (another campaign's file).
    KeyboardInterrupt
        Re-raised after pending trials are cancelled; every finished trial is on disk.
    """
    n = (os.cpu_count() or 1) if workers is None else workers
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 1:
        raise InputError("workers", "a positive int or None", repr(workers))
    by_key = _normalise(specs)
    norm = list(by_key.values())
    path = pathlib.Path(results_path) if results_path is not None else None
    if path is not None:
        check_results_path(path)
    out = _finished(path, by_key, rerun_errors, check)
    todo = [s for s in norm if s["key"] not in out]
    if progress and out:
        print(f"resumed {len(out)} finished trials from {path}", file=sys.stderr, flush=True)

    from ..optional import progress_bar

    bar = progress_bar(total=len(norm), initial=len(out), desc=desc, disable=not progress)
    if path is not None and todo:
        path.parent.mkdir(parents=True, exist_ok=True)
    fh = open(path, "ab") if path is not None and todo else None

    def record(spec: dict, result: dict) -> None:
        line = _dumps({"key": spec["key"], "spec": spec, "result": result})
        if fh is not None:
            fh.write(line.encode() + b"\n")
            fh.flush()
            os.fsync(fh.fileno())
        out[spec["key"]] = json.loads(line)
        if "error" in result:
            bar.set_postfix(errors=sum("error" in r["result"] for r in out.values()),
                            refresh=False)
        bar.update(1)

    try:
        if todo and scheduler is not None:
            _run_dask(trial_fn, todo, scheduler, record)
        elif n > 1 and len(todo) > 1:
            _run_pool(trial_fn, todo, min(int(n), len(todo)), record)
        else:
            for spec in todo:  # in-process: no pool, easy to debug
                record(spec, _run_trial(trial_fn, spec))
    finally:
        bar.close()
        if fh is not None:
            fh.close()
    return [out[s["key"]] for s in norm]


def _run_pool(trial_fn, todo, n, record) -> None:
    try:
        pickle.dumps(trial_fn)
    except Exception as exc:  # noqa: BLE001
        raise InputError("trial_fn", "a picklable top-level function for workers > 1",
                         f"{trial_fn!r} ({exc})") from None
    fork = sys.platform.startswith("linux") and "fork" in mp.get_all_start_methods()
    ctx = mp.get_context("fork" if fork else "spawn")
    ex = cf.ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_worker_init)
    futs: dict = {}
    try:
        for spec in todo:
            futs[ex.submit(_run_trial, trial_fn, spec)] = spec
        for fut in cf.as_completed(futs):
            record(futs.pop(fut), fut.result())
    except BaseException:
        ex.shutdown(wait=False, cancel_futures=True)
        for fut, spec in list(futs.items()):  # keep trials that finished meanwhile
            if fut.done() and not fut.cancelled() and fut.exception() is None:
                record(spec, fut.result())
        for p in list((getattr(ex, "_processes", None) or {}).values()):
            p.terminate()
        raise
    ex.shutdown(wait=True)


def _run_dask(trial_fn, todo, scheduler, record) -> None:
    from ..optional import require

    distributed = require("distributed", "run_campaign(scheduler=...)")
    own = not (hasattr(scheduler, "submit") and hasattr(scheduler, "gather"))
    client = distributed.Client(scheduler, set_as_default=False) if own else scheduler
    futs: dict = {}
    try:
        for spec in todo:
            futs[client.submit(_run_trial, trial_fn, spec, pure=False)] = spec
        for fut in distributed.as_completed(list(futs), loop=client.loop):
            try:
                result = fut.result()
            except Exception as exc:  # a trial that repeatedly killed its workers
                if type(exc).__name__ != "KilledWorker":
                    raise
                result = {"error": repr(exc),
                          "traceback": "".join(traceback.format_exception(exc))}
            record(futs.pop(fut), result)
    except BaseException:
        client.cancel(list(futs))
        raise
    finally:
        if own:
            client.close()
