"""The files of a campaign: its JSON-lines results file and the folders it writes.

A results file holds one record ``{"key", "spec", "result"}`` per line. Reading it skips
(with a warning) lines that are not records; everything else that makes a file or folder
unusable (a directory where the file should be, no permission, a result the campaign's
check refuses) is a :class:`CampaignFileError` whose message names the path and says what
to do, raised before any trial runs.
"""

from __future__ import annotations

import json
import os
import pathlib
import warnings

from ..exceptions import SuperrError
from ..warnings import SuperrWarning

__all__ = ["CampaignFileError", "CampaignMismatchError", "check_experiment_files",
           "check_folder", "check_results_path", "load_records", "load_results"]


class CampaignFileError(SuperrError, ValueError):
    """A campaign file or folder cannot be used (a directory, unreadable or unwritable, a
    malformed result, a corrupt trial record); the message names it and what to do."""


class CampaignMismatchError(CampaignFileError):
    """The results file records a key with a different spec: another campaign's file."""


def _parse(raw: bytes):
    """One campaign record from a line, or None if the line is not one."""
    try:
        rec = json.loads(raw)
    except ValueError:
        return None
    if not (isinstance(rec, dict) and isinstance(rec.get("key"), str)
            and isinstance(rec.get("spec"), dict) and isinstance(rec.get("result"), dict)):
        return None
    return rec


def _read(path: pathlib.Path) -> bytes:
    """The bytes of a results file (b"" if there is none yet); a folder or an unreadable file
    is a :class:`CampaignFileError` naming it."""
    if path.is_dir():
        raise CampaignFileError(f"{path} is a directory, not a campaign results file: move it "
                                "away or use another results path (--out)")
    try:
        return path.read_bytes() if path.exists() else b""
    except OSError as exc:
        raise CampaignFileError(f"{path}: cannot read the campaign results ({exc.strerror}); "
                                "fix its permissions or use another results path (--out)") \
            from None


def _load(path: pathlib.Path, repair: bool = True, lines: dict | None = None,
          drop=frozenset()) -> dict[str, dict]:
    """Read a results file. Lines that are not campaign records (a run killed while writing
    its last line, a damaged disk, a hand edit) are reported and skipped, so their trials
    are rerun; with ``repair`` the file is rewritten without them (and without the records
    of the keys in ``drop``). ``lines``, if given, receives each key's line number."""
    data = _read(path)
    records, bad, good, dropped = {}, [], [], False
    for i, raw in enumerate(data.split(b"\n")):
        if not raw.strip():
            continue
        rec = _parse(raw)
        if rec is None:
            bad.append(i + 1)
            continue
        if rec["key"] in drop:
            dropped = True
            continue
        good.append(raw)
        if rec["key"] not in records:
            records[rec["key"]] = rec
            if lines is not None:
                lines[rec["key"]] = i + 1
    if bad:
        warnings.warn(f"{path}: line(s) {bad[:10]} are not campaign records (corrupt or "
                      "truncated by a killed run); skipped, their trials will be rerun",
                      SuperrWarning, stacklevel=3)
    if repair and (bad or dropped):
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_bytes(b"".join(g + b"\n" for g in good))
        os.replace(tmp, path)
    elif repair and data and not data.endswith(b"\n"):
        with open(path, "ab") as f:  # complete record killed before its newline
            f.write(b"\n")
    return records


def check_folder(path, what: str = "campaign folder") -> pathlib.Path:
    """Make ``path`` a folder superr can write to (by writing a probe file), or raise
    :class:`CampaignFileError` naming it; call before the work that would fill it."""
    path = pathlib.Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / f".superr-probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        if path.is_file():
            why, fix = "it is a file", "move that file away"
        else:
            why, fix = exc.strerror or str(exc), "fix its permissions"
        raise CampaignFileError(f"{path}: cannot write the {what} there ({why}); {fix} or "
                                "use another --out") from None
    return path


def check_results_path(path) -> pathlib.Path:
    """A results file ``path`` that :func:`run_campaign` can read and append to (its folder
    writable, not a directory), or :class:`CampaignFileError` naming it."""
    path = pathlib.Path(path)
    _read(path)
    check_folder(path.parent, "campaign results file")
    if path.exists() and not os.access(path, os.W_OK):
        raise CampaignFileError(f"{path}: the campaign results file is read-only; fix its "
                                "permissions or use another --out")
    return path


def load_results(path) -> list[dict]:
    """The records ``{"key", "spec", "result"}`` of a results file, in file order.

    Read-only: damaged lines are skipped (with a warning), not repaired; a key appearing
    twice keeps its first record.
    """
    return list(_load(pathlib.Path(path), repair=False).values())


def load_records(out_dir, experiment) -> dict[str, list[dict]]:
    """Trial records (``--record``: ``OUT/EXPERIMENT/METHOD/*.json``) under ``out_dir``, by
    method. A file that is no trial record raises :class:`CampaignFileError` naming it."""
    import glob

    by: dict[str, list[dict]] = {}
    for path in sorted(glob.glob(os.path.join(out_dir, experiment, "*", "*.json"))):
        try:
            with open(path) as f:
                rec = json.load(f)
            if not isinstance(rec, dict):
                raise ValueError(f"a JSON {type(rec).__name__}, not an object")
        except (OSError, ValueError) as exc:
            raise CampaignFileError(
                f"{path}: not a readable trial record ({exc}); delete it and the campaign's "
                f"{experiment}_*.jsonl in {out_dir} to run its trials again, or pass "
                "--no-record") from None
        by.setdefault(rec.get("method", os.path.basename(os.path.dirname(path))), []).append(rec)
    return by


def check_experiment_files(out_dir, experiment, results_path, record: bool) -> None:
    """Before any trial of a closed-loop experiment: its results file, and with ``record``
    the record folders (writable) and the records already there (readable)."""
    check_results_path(results_path)
    if record:
        folder = os.path.join(out_dir, experiment)
        check_folder(folder, "trial records")
        for sub in sorted(os.listdir(folder)):
            if os.path.isdir(os.path.join(folder, sub)):
                check_folder(os.path.join(folder, sub), "trial records")
        load_records(out_dir, experiment)
