"""What the commands write and show: output folders that are whole or say they are not,
resumable work in parts, JSON files written atomically, and progress on stderr.

An output folder (``OutputFolder``) is locked for one writer (``fcntl.flock``, dropped by the
operating system when the writer dies), checked writable before any work, and carries a
manifest, ``run.json``: the command, versions, ``status`` (``running``, ``complete`` or
``failed``) and every file the run wrote with its sha256. The manifest is written first
(``running``) and completed last; every file goes in through a temporary file and a rename.
Files an earlier run left in the folder stay until this run replaces them or completes, and
are then removed, so a complete folder holds one run. Readers trust a folder only through
``trusted_manifest`` (complete, and every file's sha256 as listed); ``verify_folder`` says
what is wrong with one. ``PartStore`` keeps resumable work (a cohort: one part per subject
and seed) in parts that are each written the same way, with their own small manifest, so a
resumed run keeps the complete parts and redoes the rest.
"""

from __future__ import annotations

import datetime
import json
import math
import os
import re
import shutil
import socket
import sys
import time
from collections.abc import Callable, Sequence
from contextlib import contextmanager
from pathlib import Path

from fes_mujoco import files
from fes_mujoco.errors import InputError, OutputError
from fes_mujoco.evaluation.results import json_safe

MANIFEST = "run.json"
MANIFEST_FORMAT = "fes_mujoco.run/1"
PART_MANIFEST = "part.json"
PART_FORMAT = "fes_mujoco.part/1"
PARTS = "parts"  # subfolder of an output folder that holds a PartStore's parts
STATUSES = ("running", "complete", "failed")
LINE_EVERY = 0.10  # without a terminal: a line about every 10 % of a phase's runs
PROGRESS_LINE = re.compile(r"fes-mujoco: \[[^\]]+\] ")  # how each such line starts


def is_progress_line(line: str) -> bool:
    """Whether a line of stderr is one of ``Progress``'s (``fes-mujoco: [PHASE] ...``)."""
    return PROGRESS_LINE.match(line) is not None


def duration_text(seconds: float) -> str:
    """``45 s``, ``2 min 05 s``, ``1 h 02 min``: a log's elapsed times and ETAs."""
    s = max(0, int(round(seconds)))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


class Progress:
    """Progress over all the runs of a command, counted in simulated seconds (so a 25-stride
    run weighs five 5-stride ones), with the run's label, the elapsed time and an ETA.

    On a terminal, a tqdm bar on stderr. Elsewhere (CI, ``nohup``, a pipe) plain lines on
    stderr (``fes-mujoco: [PHASE] ...``), each flushed: one when a phase starts (``phase``),
    one about every LINE_EVERY of the phase's runs (done, elapsed, ETA from the simulated
    seconds still to run at the rate of those done), one when it ends with what it took
    (``end_phase``). ``durations``: each run's simulated time, s, in the order ``begin`` will
    name them; a phase covers the next ``runs`` of them, or ``items`` of its own (solves,
    recordings) counted by ``advance``. ``enabled``/``lines``: force the bar or the lines
    (default: the bar on a terminal, the lines elsewhere); ``clock``: seconds, monotonic
    (tests pass a fake one)."""

    def __init__(self, durations: Sequence[float], stream=None, enabled: bool | None = None,
                 lines: bool | None = None, clock: Callable[[], float] = time.monotonic,
                 ) -> None:
        self.durations = [float(d) for d in durations]
        self.stream = stream or sys.stderr  # the stream of now, not of import time
        tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.enabled = tty if enabled is None else enabled
        """Whether the bar shows."""
        self.lines = (not self.enabled) if lines is None else lines
        """Whether plain lines are printed (phases, every LINE_EVERY of a phase's runs)."""
        self.clock = clock
        self.run = 0
        """Runs begun (or passed by ``finished``)."""
        self.done = 0
        """Runs known finished."""
        self.label = ""
        self.bar = None
        self._phase = None
        self.phase_s: dict[str, float] = {}
        """Each phase's seconds so far, by name (a phase opened twice: the sum)."""

    @property
    def total(self) -> float:
        return sum(self.durations)

    # ---- the lines
    def _say(self, text: str, phase: str | None = None) -> None:
        phase = phase or (self._phase["name"] if self._phase else "progress")
        print(f"fes-mujoco: [{phase}] {text}", file=self.stream, flush=True)

    def phase(self, name: str, runs: int | None = None, items: int | None = None,
              unit: str = "runs", about: str = "") -> None:
        """A phase starts (the one before, if still open, ends): ``runs`` of the next runs of
        ``durations``, or ``items`` counted by ``advance`` (``unit`` names them), or neither
        (a phase timed only, the report's). ``about``: said on its first line."""
        self.end_phase()
        if runs is not None:
            weights = self.durations[self.done:self.done + runs]
        else:
            weights = [1.0] * (items or 0)
        self._phase = {"name": name, "start": self.clock(), "first": self.done,
                       "weights": weights, "count": 0, "shown": 0, "unit": unit,
                       "runs": runs is not None}
        if self.lines:
            n = len(weights)
            what = (f"{n} {unit}" + (f", {sum(weights):.0f} sim s" if runs is not None else "")
                    if runs is not None or items is not None else "")
            self._say("start" + (f", {what}" if what else "") + (f"; {about}" if about else ""))

    def _count(self, count: int) -> None:
        """The phase's first ``count`` runs or items are done: a line at each LINE_EVERY
        crossed (one line for several crossed at once)."""
        p = self._phase
        if p is None:
            return
        n = len(p["weights"])
        count = min(count, n)
        if count <= p["count"]:
            return
        p["count"] = count
        if not self.lines or n == 0:
            return
        step = max(1, math.ceil(LINE_EVERY * n - 1e-9))
        if count // step > p["shown"] // step:
            p["shown"] = count
            self._say(self.status())

    def status(self) -> str:
        """``DONE/N UNIT (P %), ELAPSED elapsed, ETA T`` of the phase open now."""
        p = self._phase
        elapsed = self.clock() - p["start"]
        w = p["weights"]
        n, count = len(w), p["count"]
        done_w, left_w = sum(w[:count]), sum(w[count:])
        if left_w <= 0:
            eta = "0 s"
        elif done_w > 0:
            eta = duration_text(elapsed * left_w / done_w)
        else:
            eta = "unknown"
        return (f"{count}/{n} {p['unit']} ({100 * count / n:.0f} %), "
                f"{duration_text(elapsed)} elapsed, ETA {eta}")

    def advance(self, label: str = "", items: int = 1) -> None:
        """``items`` more of the phase's own items are done (not runs: a solve, a file)."""
        if self._phase is not None and not self._phase["runs"]:
            self._count(self._phase["count"] + items)

    def end_phase(self, note: str = "") -> float | None:
        """The phase open now ends: a line with its count, its time and ``note``; returns
        its seconds (None when none was open)."""
        p = self._phase
        if p is None:
            return None
        if p["runs"]:
            self._finished_runs(self.run)  # the last run begun is done when its phase is
        elapsed = self.clock() - p["start"]
        self.phase_s[p["name"]] = self.phase_s.get(p["name"], 0.0) + elapsed
        if self.lines:
            n = len(p["weights"])
            counted = f"{p['count']}/{n} {p['unit']} " if p["runs"] or n else ""
            self._say(f"done, {counted}in {duration_text(elapsed)}"
                      + (f"; {note}" if note else ""))
        self._phase = None
        return elapsed

    def ran(self) -> None:
        """The run begun last is done (its result is in)."""
        self._finished_runs(self.run)

    def _finished_runs(self, done: int) -> None:
        if done > self.done:
            self.done = done
            p = self._phase
            if p is not None and p["runs"]:
                self._count(done - p["first"])

    # ---- the bar, and the calls that drive both
    def begin(self, label: str) -> None:
        """The next run starts (the bar shows once it steps: an error in its set-up is then
        the only line); the run before it is done."""
        self._finished_runs(self.run)
        self._start(label)

    def _start(self, label: str) -> None:
        self.run += 1
        self.label = label
        self._base = sum(self.durations[:self.run - 1])

    def _open(self, desc: str = "") -> None:
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(total=round(self.total, 3), desc=desc, unit="sim s",
                            file=self.stream,
                            dynamic_ncols=True, leave=True,
                            bar_format="{desc} {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} "
                                       "{unit} [{elapsed}<{remaining}]")

    def show(self, label: str) -> None:
        """Show the bar as it stands with ``label`` (a stage before runs finish: starting the
        workers, the first batch), so the elapsed time counts from here; without a terminal,
        ``label`` as a line."""
        if self.lines:
            self._say(label)
        if not self.enabled:
            return
        desc = f"[{self.run}/{len(self.durations)}] {label}"
        self._open(desc)
        self.bar.set_description_str(desc, refresh=True)

    def __call__(self, step: int, steps: int) -> None:
        """From the loop: ``step`` of the run's ``steps`` control steps done."""
        if step >= steps:
            self._finished_runs(self.run)
        if not self.enabled:
            return
        self._open()
        self.bar.set_description_str(f"[{self.run}/{len(self.durations)}] {self.label}",
                                     refresh=False)
        d = self.durations[self.run - 1] if self.run <= len(self.durations) else 0.0
        self.bar.n = round(self._base + d * step / max(steps, 1), 3)
        self.bar.refresh()

    def finished(self, label: str, runs: int = 1) -> None:
        """``runs`` more runs are done (on a cluster's workers, or resumed): the bar moves
        past them at once."""
        if runs < 1:
            return
        self.run += runs - 1
        self._start(label)
        self._finished_runs(self.run)  # all of them at once: one line at most
        if self.enabled:
            self(1, 1)

    def close(self) -> None:
        """The last phase ends; the bar closes."""
        self.end_phase()
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def json_bytes(doc) -> bytes:
    """The JSON the commands write: indented, non-finite floats as null."""
    return (json.dumps(json_safe(doc), indent=1, allow_nan=False) + "\n").encode("utf-8")


class JsonList:
    """A JSON list a command rewrites whole after every item (results.json: a failure loses
    nothing), each item encoded once: ``bytes()`` equals ``json_bytes(items)`` byte for byte,
    so writing it after n items costs the join, not n encodings (a validate's 300 results
    re-encoded after each run cost the parent more CPU than a plant's loops). An item changed
    after ``append`` is encoded again by ``refresh``."""

    def __init__(self) -> None:
        self.items: list = []
        self._texts: list[str] = []

    @staticmethod
    def _text(doc) -> str:
        # an item of a list at depth 1: json.dumps's lines, each one space further in (JSON
        # escapes every newline inside a string, so the only newlines are its own)
        return json.dumps(json_safe(doc), indent=1, allow_nan=False).replace("\n", "\n ")

    def append(self, doc) -> None:
        self.items.append(doc)
        self._texts.append(self._text(doc))

    def refresh(self, index: int = -1) -> None:
        """Encode item ``index`` again (it was changed in place)."""
        self._texts[index] = self._text(self.items[index])

    def bytes(self) -> bytes:
        if not self._texts:
            return b"[]\n"
        return ("[\n " + ",\n ".join(self._texts) + "\n]\n").encode("utf-8")


def write_json(path: Path, doc) -> None:
    """Write atomically (unique temp file, fsync, rename; see ``files``), or to a fallback file
    in the system's temporary folder, named in the ``OutputError`` raised."""
    data = json_bytes(doc)
    files.write_or_fallback(path, lambda p: Path(p).write_bytes(data))


def _now() -> str:
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")


def _inside(folder: Path, name: str) -> Path | None:
    """folder / name when name is a plain relative path inside folder, else None."""
    rel = Path(name)
    if rel.is_absolute() or ".." in rel.parts or not rel.parts:
        return None
    return folder / rel


def _entry(path: Path) -> dict:
    return {"sha256": files.sha256_file(path), "bytes": path.stat().st_size}


def read_manifest(folder: str | Path, name: str = MANIFEST) -> dict | None:
    """The manifest of a folder as written (any status), None when there is none; InputError
    when it is not a manifest."""
    path = Path(folder) / name
    try:
        text = files.read_text(path, "manifest", "a fes-mujoco manifest")
    except InputError as exc:
        if exc.problem == "no such file":
            return None
        raise
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON ({exc.msg})", path=path, line=exc.lineno,
                         column=exc.colno, expected="a manifest written by fes-mujoco") from None
    if not isinstance(doc, dict) or doc.get("status") not in STATUSES or not isinstance(
            doc.get("files"), dict):
        raise InputError("not a fes-mujoco manifest", path=path,
                         expected=f"status one of {', '.join(STATUSES)} and a files table")
    return doc


def verify_folder(folder: str | Path) -> tuple[dict | None, list[str]]:
    """(manifest, problems): empty problems means the folder is complete and every file it
    lists is there with its sha256."""
    folder = Path(folder)
    try:
        doc = read_manifest(folder)
    except InputError as exc:
        return None, [str(exc)]
    if doc is None:
        return None, [f"{folder}: no {MANIFEST} (not a fes-mujoco output folder, or a run "
                      "was stopped before it began writing)"]
    problems = []
    if doc["status"] != "complete":
        who = f"pid {doc.get('pid', '?')}, started {doc.get('started', '?')}"
        if doc["status"] == "running":
            problems.append(f"{folder}: incomplete: its run ({who}) was stopped before it "
                            "completed, or is still running")
        else:
            problems.append(f"{folder}: incomplete: its run ({who}) failed: "
                            f"{doc.get('error', '?')}")
    for name, entry in sorted(doc["files"].items()):
        path = _inside(folder, name)
        if path is None:
            problems.append(f"{folder}: manifest lists {name!r}, outside the folder")
        elif not path.is_file():
            problems.append(f"{path}: listed in {MANIFEST} but missing")
        elif files.sha256_file(path) != entry.get("sha256"):
            problems.append(f"{path}: sha256 differs from {MANIFEST} (changed after the run)")
    return doc, problems


def trusted_manifest(folder: str | Path) -> dict:
    """The manifest of a complete, unchanged output folder; InputError naming what is wrong
    otherwise (what readers of a folder call first)."""
    doc, problems = verify_folder(folder)
    if problems:
        raise InputError(problems[0] + (f" (and {len(problems) - 1} more)"
                                        if len(problems) > 1 else ""),
                         expected="a complete fes-mujoco output folder (rerun the command)")
    return doc


class OutputFolder:
    """A command's output folder, written whole or marked incomplete::

        with OutputFolder(out, command) as folder:   # lock, check, run.json "running"
            folder.write_json("results.json", results)
            folder.write_with("fig.png", lambda tmp: fig.savefig(tmp))
        # run.json "complete" on a clean exit, "failed" (with the error) on an exception

    ``need_bytes``: about how much the run will write (refused up front if not free).
    """

    def __init__(self, path: str | Path, command: str = "", need_bytes: int = 0) -> None:
        self.path = Path(path)
        self.command = command
        self.need_bytes = need_bytes
        self.lock = files.FolderLock(self.path)
        self.doc: dict = {}
        self.exit_code: int | None = None

    # ---- opening and closing
    def _holder(self) -> str:
        try:
            doc = read_manifest(self.path)
        except InputError:
            return ""
        if not doc:
            return ""
        return f"pid {doc.get('pid', '?')}, started {doc.get('started', '?')}: " \
               f"{doc.get('command', '?')}"

    def open(self) -> OutputFolder:
        files.probe_folder(self.path, need_bytes=self.need_bytes)
        self.lock.acquire(self._holder)
        try:
            files.remove_leftovers(self.path)
            try:
                old = read_manifest(self.path)
            except InputError as exc:  # someone else's run.json: not ours to replace
                raise InputError(f"{exc}; remove it or choose another output folder") from None
            earlier = set()
            if old:
                earlier = set(old["files"]) | set(old.get("earlier_files", []))
            from fes_mujoco.evaluation.results import versions

            self.doc = {"format": MANIFEST_FORMAT, "status": "running",
                        "command": self.command, "argv": list(sys.argv), "cwd": os.getcwd(),
                        "pid": os.getpid(), "host": socket.gethostname(), "started": _now(),
                        "finished": None, "versions": versions(), "files": {},
                        "earlier_files": sorted(e for e in earlier if e != MANIFEST)}
            self._save()
        except BaseException:
            self.lock.release()
            raise
        return self

    def __enter__(self) -> OutputFolder:
        return self.open()

    def __exit__(self, kind, exc, tb) -> None:
        if exc is None:
            self.complete()
        else:
            self.fail(f"{type(exc).__name__}: {exc}")

    def complete(self, exit_code: int | None = None) -> None:
        """Remove what earlier runs left and this run did not replace; mark complete."""
        if self.lock.fd is None:
            return
        try:
            for name in self.doc["earlier_files"]:
                path = _inside(self.path, name)
                if path is not None and path.is_file() and not path.is_symlink():
                    path.unlink()
            self.doc["earlier_files"] = []
            self.doc.update(status="complete", finished=_now(),
                            exit_code=self.exit_code if exit_code is None else exit_code)
            self._save()
        finally:
            self.lock.release()

    def fail(self, error: str) -> None:
        """Mark the run failed (best effort: on a full disk run.json stays "running", which
        readers treat the same) and release the folder."""
        if self.lock.fd is None:
            return
        try:
            self.doc.update(status="failed", finished=_now(), error=error)
            self._save()
        except (OSError, OutputError):
            pass
        finally:
            self.lock.release()

    def _save(self) -> None:
        data = json_bytes(self.doc)
        try:
            files.atomic_write(self.path / MANIFEST, data)
        except OSError as exc:
            raise OutputError(f"could not write {self.path / MANIFEST}: {files.reason(exc)}",
                              path=self.path / MANIFEST) from None

    # ---- writing files
    def file(self, name: str) -> Path:
        """The path of a file of this folder (relative name, may have a subfolder)."""
        path = _inside(self.path, name)
        if path is None:
            raise ValueError(f"output file names are relative paths inside the folder: {name!r}")
        return path

    def write_with(self, name: str, write, what: str | None = None) -> Path:
        """``write(tmp_path)`` fills a temporary file that then replaces ``name``; listed in the
        manifest with its sha256. On failure the content goes to a fallback file in the
        system's temporary folder, named in the ``OutputError`` raised."""
        path = self.file(name)
        if path.parent != self.path:
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise OutputError(f"cannot create {path.parent}: {files.reason(exc)}",
                                  path=path.parent) from None
        files.write_or_fallback(path, write, what or f"the content of {name}")
        self.doc["files"][name] = _entry(path)
        if name in self.doc["earlier_files"]:
            self.doc["earlier_files"].remove(name)
        self._save()
        return path

    def write_bytes(self, name: str, data: bytes, what: str | None = None) -> Path:
        return self.write_with(name, lambda p: Path(p).write_bytes(data), what)

    def write_text(self, name: str, text: str, what: str | None = None) -> Path:
        return self.write_bytes(name, text.encode("utf-8"), what)

    def write_json(self, name: str, doc, what: str | None = None) -> Path:
        """``doc`` as ``json_bytes`` writes it (a ``JsonList``: its bytes, the same)."""
        data = doc.bytes() if isinstance(doc, JsonList) else json_bytes(doc)
        return self.write_bytes(name, data, what or f"the content of {name}")


# ---- resumable work
_KEY = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,127}")


class Part:
    """One part being written: its files go in atomically; ``PartStore.part`` completes it."""

    def __init__(self, path: Path, doc: dict) -> None:
        self.path, self.doc = path, doc

    def _save(self) -> None:
        files.atomic_write(self.path / PART_MANIFEST, json_bytes(self.doc))

    def write_with(self, name: str, write) -> Path:
        path = _inside(self.path, name)
        if path is None or name == PART_MANIFEST:
            raise ValueError(f"a part's file names are plain relative names, not {name!r}")
        path.parent.mkdir(parents=True, exist_ok=True)
        with files.atomic_path(path) as tmp:
            write(tmp)
        self.doc["files"][name] = _entry(path)
        return path

    def write_bytes(self, name: str, data: bytes) -> Path:
        return self.write_with(name, lambda p: Path(p).write_bytes(data))

    def write_json(self, name: str, doc) -> Path:
        return self.write_bytes(name, json_bytes(doc))


class PartStore:
    """Resumable work as parts under ``folder/parts/KEY/``, each with its own ``part.json``::

        store = PartStore(folder.path)              # inside a locked OutputFolder
        for key in keys:
            if store.is_complete(key, meta):        # whole and for the same work: keep
                continue
            with store.part(key, meta) as part:     # any earlier attempt is removed first
                part.write_json("result.json", doc)

    A part's manifest is written first (``running``) and completed last, listing its files with
    their sha256; only a complete part whose files match and whose ``meta`` (what the part is
    for: its spec, versions) equals the caller's is trusted. Keys are plain names
    (letters, digits, ``.``, ``_``, ``-``). The caller holds the folder's lock.
    """

    def __init__(self, folder: str | Path) -> None:
        self.root = Path(folder) / PARTS

    def _dir(self, key: str) -> Path:
        if not _KEY.fullmatch(key):
            raise ValueError(f"a part key is letters, digits, '.', '_' and '-', not {key!r}")
        return self.root / key

    def manifest(self, key: str) -> dict | None:
        """The part's manifest as written (any status), or None."""
        try:
            return read_manifest(self._dir(key), PART_MANIFEST)
        except InputError:
            return None

    def is_complete(self, key: str, meta=None, verify: bool = True) -> bool:
        """Whether part ``key`` is complete, for this ``meta`` (when given), and (``verify``)
        every file it lists is there with its sha256."""
        doc = self.manifest(key)
        if doc is None or doc["status"] != "complete" or doc.get("format") != PART_FORMAT:
            return False
        if meta is not None and doc.get("meta") != json.loads(json_bytes(meta)):
            return False
        if verify:
            folder = self._dir(key)
            for name, entry in doc["files"].items():
                path = _inside(folder, name)
                if path is None or not path.is_file() or files.sha256_file(path) != entry.get(
                        "sha256"):
                    return False
        return True

    def complete_keys(self, verify: bool = True) -> list[str]:
        """Keys of every trusted part, sorted."""
        if not self.root.is_dir():
            return []
        return sorted(p.name for p in self.root.iterdir()
                      if p.is_dir() and _KEY.fullmatch(p.name)
                      and self.is_complete(p.name, verify=verify))

    def file(self, key: str, name: str) -> Path:
        """A file of a complete part (InputError when the part is not complete)."""
        if not self.is_complete(key, verify=False):
            raise InputError(f"part {key!r} is not complete", path=self._dir(key),
                             expected="a complete part (redo it)")
        path = _inside(self._dir(key), name)
        if path is None or name not in (self.manifest(key) or {}).get("files", {}):
            raise InputError(f"part {key!r} has no file {name!r}", path=self._dir(key))
        return path

    def load_json(self, key: str, name: str):
        path = self.file(key, name)
        return json.loads(files.read_text(path, "result", "a part's JSON file"))

    def discard(self, key: str) -> None:
        """Remove part ``key`` whatever its state."""
        folder = self._dir(key)
        if folder.is_symlink() or folder.is_file():
            folder.unlink()
        elif folder.exists():
            shutil.rmtree(folder)

    @contextmanager
    def part(self, key: str, meta=None):
        """Write part ``key`` afresh: an earlier attempt is removed, the manifest is written
        ``running`` first and ``complete`` when the block ends cleanly; on an exception the
        part stays incomplete (and is redone next time)."""
        folder = self._dir(key)
        self.discard(key)
        folder.mkdir(parents=True)
        files.fsync_dir(self.root)
        doc = {"format": PART_FORMAT, "key": key, "status": "running",
               "meta": json.loads(json_bytes(meta)), "started": _now(), "files": {}}
        part = Part(folder, doc)
        part._save()
        yield part
        doc.update(status="complete", finished=_now())
        part._save()
