"""Shipping a spec to workers that do not see the client's files: its text and its FMU's bytes.

On a real cluster (workers on other hosts, or started in another folder) a spec path means
nothing to a worker. So the client reads each spec once — its TOML text, the FMU it names and its
warm starts (``[search] warm_start``: counterexample CSVs, each with the start values beside it) —
and a job travels with a :class:`ShippedSpec` factory instead of the path: the spec's text, the
warm starts' texts, and the FMU's SHA-256 and file name. The FMU's bytes travel separately, once per worker (the Dask
runner registers a worker plugin, :mod:`.fmu_plugin`), and each worker keeps them in a cache
folder keyed by the hash (:func:`cache_dir`, ``$FMU_FALSIFIER_CACHE``), so a worker writes each FMU once, however
many runs use it. The worker then rebuilds the spec from its text with the FMU pointing at the
cached copy and the warm starts at theirs, written once per worker under the same folder
(:func:`~fmu_falsifier.spec.load_spec_text`); the row's ``spec`` is still the client's
reference, so results, resume and tables are the same as for a local campaign.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

from ..report import start_file
from .jobs import CampaignError, Job, ProblemSetup, Row, error_row, run_job, spec_setup

#: The environment variable naming a worker's FMU cache folder.
CACHE_ENV = "FMU_FALSIFIER_CACHE"


def cache_dir() -> Path:
    """The folder where a worker keeps shipped FMUs: ``$FMU_FALSIFIER_CACHE`` or the temp folder's."""
    return Path(os.environ.get(CACHE_ENV) or Path(tempfile.gettempdir()) / "fmu-falsifier-cache")


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


@dataclass(frozen=True)
class ShippedSpec:
    """A problem factory that rebuilds a spec from its text and the worker's cached FMU.

    ``path`` is the spec's path on the client: it names the spec in messages, and the FMU's
    path in the text is not resolved against it. Picklable and small: the FMU's bytes are not
    in it (they are shipped once per worker, see :func:`run_shipped`).
    """

    path: str
    text: str
    fmu_sha256: str
    fmu_name: str
    #: the spec's warm starts, in order: per CSV, its file name, its text and the text of the start
    #: values beside it (``X.start.json``; ``None`` when there is none)
    warm_starts: tuple[tuple[str, str, str | None], ...] = ()

    @property
    def cache_key(self) -> str:
        """What the worker's problem cache keys this factory by (the texts and the FMU, by hash)."""
        return f"shipped:{sha256(repr((self.text, self.warm_starts)).encode())}:{self.fmu_sha256}"

    @property
    def fmu_file(self) -> Path:
        """Where this worker keeps the FMU: ``cache_dir()/SHA256/NAME``."""
        return cache_dir() / self.fmu_sha256 / self.fmu_name

    def __call__(self, spec_ref: str) -> ProblemSetup:
        from ..spec import load_spec_text

        requirement = str(spec_ref).partition("#")[2]
        warm = [store_text(name, csv, beside) for name, csv, beside in self.warm_starts]
        spec = load_spec_text(self.text, self.path, fmu_path=self.fmu_file, warm_start=warm)
        return spec_setup(spec, requirement or None)


def pack_spec(path: str) -> tuple[ShippedSpec, bytes]:
    """The client's half: the spec at ``path`` as a :class:`ShippedSpec` and its FMU's bytes.

    Loads (validates) the spec here, so a bad spec fails on the client with the loader's message.
    """
    from ..spec import load_spec

    spec = load_spec(path)
    try:
        data = Path(spec.fmu_path).read_bytes()
    except OSError as exc:
        raise CampaignError(f"{path}: fmu: cannot read {spec.fmu_path} to ship it to the workers: {exc}") from None
    warm = []
    for csv in spec.warm_start:
        beside = start_file(csv)
        try:
            warm.append((csv.name, csv.read_text(encoding="utf-8"),
                         beside.read_text(encoding="utf-8") if beside.is_file() else None))
        except (OSError, UnicodeDecodeError) as exc:
            raise CampaignError(f"{path}: [search] warm_start: cannot read {csv} to ship it to the workers: "
                                f"{exc}") from None
    return ShippedSpec(str(path), spec.text, sha256(data), Path(spec.fmu_path).name, tuple(warm)), data


def store_text(name: str, text: str, beside: str | None) -> Path:
    """The worker's copy of a shipped warm start: ``cache_dir()/warm/SHA256/NAME`` (and its start values
    beside it), written once; the folder is named by the hash of both texts."""
    folder = cache_dir() / "warm" / sha256(repr((text, beside)).encode())
    target = folder / name
    for path, content in ((target, text), (start_file(target), beside)):
        if content is not None and not path.is_file():
            _write_atomically(path, content.encode("utf-8"))
    return target


def store_fmu(factory: ShippedSpec, data: bytes) -> Path:
    """The worker's half: the FMU in the cache folder (written once, atomically, checked by hash)."""
    target = factory.fmu_file
    if target.is_file() and target.stat().st_size == len(data):
        return target
    if sha256(data) != factory.fmu_sha256:
        raise CampaignError(f"{factory.path}: the FMU's bytes arrived with another SHA-256 than was sent")
    _write_atomically(target, data)
    return target


def _write_atomically(target: Path, data: bytes) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=".part-")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, target)          # another process of this host may have written it too: same bytes
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def run_shipped(job: Job, fmu: bytes | None = None) -> Row:
    """Run a job whose factory is a :class:`ShippedSpec` on a worker that has its FMU in the cache
    (or caching it first from ``fmu``, its bytes)."""
    assert isinstance(job.factory, ShippedSpec)
    try:
        if fmu is not None:
            store_fmu(job.factory, fmu)
        elif not job.factory.fmu_file.is_file():
            raise CampaignError(f"{job.factory.fmu_file} is missing (the worker plugin did not run here)")
    except (OSError, CampaignError) as exc:
        return error_row(job, f"cannot cache the FMU on the worker: {exc}")
    return run_job(job)
