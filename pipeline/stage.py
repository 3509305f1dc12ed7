"""Running pipeline stages over a job folder, resumably (docs/architecture.md, Data on disk
and Stages).

A job is a plain dictionary (saved as ``job.json``): the two products (label paths, each
with its ISD beside it), the crop windows <x, y, width, height> in full-image pixels, and
parameters. Each stage reads the spec and the folders of earlier stages and writes its own
folder; it is built under ``<folder>.partial`` and renamed when its ``done.json`` is
written, so a folder with a ``done.json`` is always complete. A stage whose ``done.json``
records the same key (its parameters and its inputs' keys) is skipped on resume. A stage
that fails leaves ``<folder>.failed`` beside the good ones, and the log says which stage
failed, with which parameters.
"""

from __future__ import annotations

import hashlib
import json
import logging
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pipeline.errors import OhrcError
from pipeline.fileio import write_json
from pipeline.parameters import Parameter, resolve

log = logging.getLogger("ohrc.pipeline")

Progress = Callable[[str, float, float], None]
"""Called with (stage name, fraction of that stage done, fraction of the job done)."""


class StageError(OhrcError):
    """A stage failed: ``stage`` names it; the message says why and what to try."""

    def __init__(self, stage: str, message: str) -> None:
        super().__init__(f"stage {stage} failed: {message}")
        self.stage = stage


class Cancelled(OhrcError):
    """The job was cancelled between two units of work (tiles, iterations)."""


@dataclass
class StageContext:
    """What a stage function gets: the spec, its output folder, its inputs' folders, and
    the means to report progress, notice cancellation and map work over Dask."""

    spec: dict[str, Any]
    job_dir: Path
    out: Path
    inputs: dict[str, Path]
    report: Callable[[float], None] = lambda fraction: None
    cancelled: Callable[[], bool] = lambda: False
    client: Any = None  # a distributed.Client, or None for serial work

    def check_cancelled(self) -> None:
        """Raise Cancelled when the job's cancellation was requested."""
        if self.cancelled():
            raise Cancelled("cancelled at the user's request")


@dataclass(frozen=True)
class Stage:
    """A pipeline stage: its name, folder, the spec entries it reads (``inputs``: products,
    windows, reference DTM), and its function (which writes into ``context.out`` and returns
    its figures as a JSON-able dict). ``settings``: its declared parameters
    (``pipeline.parameters``), filled with their defaults before it runs; ``needs``: stages
    whose outputs it reads; ``uses``: stages whose outputs it reads when the chain has them
    (finished), e.g. for an optional figure."""

    name: str
    folder: str
    inputs: tuple[str, ...]
    function: Callable[[StageContext], dict[str, Any]]
    settings: tuple[Parameter, ...] = field(default=())
    needs: tuple[str, ...] = field(default=())
    uses: tuple[str, ...] = field(default=())

    @property
    def parameters(self) -> tuple[str, ...]:
        """Every spec entry its output depends on: its inputs and its settings that change
        the output."""
        return (*self.inputs, *(p.name for p in self.settings if p.affects_output))


def declared(stages: list[Stage]) -> list[Parameter]:
    """The parameters the stages declare, each once (a parameter two stages read is one
    declaration); ValueError when two declarations share a name."""
    found: dict[str, Parameter] = {}
    for stage in stages:
        for parameter in stage.settings:
            if found.setdefault(parameter.name, parameter) is not parameter:
                raise ValueError(f"parameter {parameter.name} is declared twice")
    return list(found.values())


def stage_range(stages: list[Stage], text: str | None) -> list[Stage]:
    """The stages named by ``FIRST..LAST`` (or one name, or all for None)."""
    names = [stage.name for stage in stages]
    if not text:
        return list(stages)
    first, _, last = text.partition("..")
    last = last or first
    for name in (first, last):
        if name not in names:
            raise OhrcError(f"unknown stage {name!r}: the stages are {', '.join(names)}")
    i, j = names.index(first), names.index(last)
    if i > j:
        raise OhrcError(f"stage range {text!r} runs backwards: {first} comes after {last}")
    return list(stages[i : j + 1])


def stage_key(stage: Stage, spec: dict[str, Any], input_keys: dict[str, str]) -> str:
    """The digest of what a stage's output depends on: its parameters (resolved values: a
    changed default changes the key) and its inputs."""
    payload = {
        "stage": stage.name,
        "parameters": {k: spec.get(k) for k in stage.parameters},
        "inputs": input_keys,
    }
    return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()


def read_done(folder: Path) -> dict[str, Any] | None:
    """A finished stage folder's ``done.json``, or None when the stage has not finished."""
    try:
        return json.loads((folder / "done.json").read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def read_finished(folder: Path) -> dict[str, Any]:
    """The ``done.json`` of an input stage's folder, which the runner finished before the
    stages reading it; OhrcError when it has not finished."""
    done = read_done(folder)
    if done is None:
        raise OhrcError(f"{folder} holds no finished stage (no readable done.json)")
    return done


def run_stages(
    stages: list[Stage],
    spec: dict[str, Any],
    job_dir: Path,
    *,
    selection: str | None = None,
    progress: Progress | None = None,
    cancelled: Callable[[], bool] | None = None,
    client: Any = None,
) -> dict[str, dict[str, Any]]:
    """Run the selected stages of ``stages`` over ``job_dir``; return each stage's done.json.

    Stages before the selection must have finished already (their folders are inputs).
    The spec's parameters are resolved first (defaults filled, values checked).
    """
    spec = resolve(declared(stages), spec)
    job_dir = Path(job_dir)
    job_dir.mkdir(parents=True, exist_ok=True)
    _save_spec(spec, job_dir)
    handler = logging.FileHandler(job_dir / "log.txt")
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
    handler.setLevel(logging.INFO)
    level = log.level
    log.setLevel(logging.INFO)
    log.addHandler(handler)
    try:
        return _run(
            stages,
            spec,
            job_dir,
            stage_range(stages, selection),
            progress,
            cancelled or (lambda: False),
            client,
        )
    finally:
        log.removeHandler(handler)
        log.setLevel(level)
        handler.close()


def _run(
    stages: list[Stage],
    spec: dict[str, Any],
    job_dir: Path,
    selected: list[Stage],
    progress: Progress | None,
    cancelled: Callable[[], bool],
    client: Any,
) -> dict[str, dict[str, Any]]:
    results: dict[str, dict[str, Any]] = {}
    keys: dict[str, str] = {}
    for stage in stages:
        folder = job_dir / stage.folder
        input_keys = {name: keys[name] for name in (*stage.needs, *stage.uses) if name in keys}
        if stage not in selected:
            done = read_done(folder)
            if done is not None:
                keys[stage.name], results[stage.name] = done["key"], done
            continue
        missing = [name for name in stage.needs if name not in keys]
        if missing:
            raise StageError(
                stage.name, f"needs the output of {', '.join(missing)}: run those stages first"
            )
        index = selected.index(stage)

        def report(fraction: float, name=stage.name, index=index) -> None:
            if progress:
                progress(name, fraction, (index + min(max(fraction, 0.0), 1.0)) / len(selected))

        key = stage_key(stage, spec, input_keys)
        done = read_done(folder)
        if done is not None and done.get("key") == key:
            log.info("stage %s: finished before with the same inputs, skipped", stage.name)
            report(1.0)
        else:
            inputs = {s.name: job_dir / s.folder for s in stages if s.name in input_keys}
            done = _run_one(
                stage, spec, job_dir, folder, inputs, key, input_keys, report, cancelled, client
            )
        keys[stage.name], results[stage.name] = key, done
    return results


def _run_one(
    stage: Stage,
    spec: dict[str, Any],
    job_dir: Path,
    folder: Path,
    inputs: dict[str, Path],
    key: str,
    input_keys: dict[str, str],
    report: Callable[[float], None],
    cancelled: Callable[[], bool],
    client: Any,
) -> dict[str, Any]:
    partial = _working_folder(folder, key)
    parameters = {k: spec.get(k) for k in stage.parameters}
    log.info("stage %s: started with %s", stage.name, json.dumps(parameters, default=str))
    context = StageContext(spec, job_dir, partial, inputs, report, cancelled, client)
    started = time.perf_counter()
    try:
        report(0.0)
        figures = stage.function(context)
    except Cancelled:
        log.warning("stage %s: cancelled (its finished tiles are kept for a resume)", stage.name)
        raise
    except Exception as exc:
        failed = folder.with_name(folder.name + ".failed")
        shutil.rmtree(failed, ignore_errors=True)
        partial.rename(failed)
        message = str(exc) if isinstance(exc, OhrcError) else f"{type(exc).__name__}: {exc}"
        log.error(
            "stage %s failed with parameters %s: %s",
            stage.name,
            json.dumps(parameters, default=str),
            message,
        )
        raise StageError(stage.name, message) from exc
    done = {
        "stage": stage.name,
        "key": key,
        "inputs": input_keys,
        "parameters": parameters,
        "figures": figures,
        "seconds": time.perf_counter() - started,
        "finished": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    (partial / KEY_FILE).unlink(missing_ok=True)
    write_json(done, partial / "done.json")
    if folder.exists():
        shutil.rmtree(folder)
    partial.rename(folder)
    shutil.rmtree(folder.with_name(folder.name + ".failed"), ignore_errors=True)
    log.info(
        "stage %s: done in %.1f s: %s",
        stage.name,
        done["seconds"],
        json.dumps(figures, default=str),
    )
    report(1.0)
    return done


def _working_folder(folder: Path, key: str) -> Path:
    """The folder a stage is built in, ``<folder>.partial``: kept from an interrupted,
    cancelled or failed run with the same key (``KEY_FILE``), whose finished units of work
    (tiles: ``pipeline.stages.tiles``) the stage then reuses; otherwise made empty."""
    partial = folder.with_name(folder.name + ".partial")
    failed = folder.with_name(folder.name + ".failed")
    for candidate in (partial, failed):
        try:
            same = (candidate / KEY_FILE).read_text() == key
        except OSError:
            same = False
        if same:
            if candidate is failed:
                shutil.rmtree(partial, ignore_errors=True)
                failed.rename(partial)
            log.info("stage %s: resuming in %s", folder.name, partial.name)
            return partial
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir()
    (partial / KEY_FILE).write_text(key)
    return partial


KEY_FILE = "key.txt"
"""The stage key a working folder was started with."""


def _save_spec(spec: dict[str, Any], job_dir: Path) -> None:
    """Write ``job.json`` (the latest spec; the stage keys decide what is reused)."""
    path = job_dir / "job.json"
    if path.exists():
        existing = json.loads(path.read_text())
        if existing != json.loads(json.dumps(spec, default=str)):
            changed = sorted(k for k in set(existing) | set(spec) if existing.get(k) != spec.get(k))
            log.info("job.json updated (changed: %s)", ", ".join(changed))
    write_json(json.loads(json.dumps(spec, default=str)), path)
