"""SSP import: ``cdpr-cosim run SYSTEM.ssp`` runs an SSP 1.0 package with our master.

:func:`read_ssp` reads the package's ``SystemStructure.ssd``: the system's FMU components (``source`` a file
inside the package), their parameter bindings (an ``.ssv`` file inside the package, or inline parameter
values; Real parameters), the connections between component connectors, the DefaultExperiment's start and
stop time, and the fixed exchange step of the OSP annotation (``osp:FixedStepAlgorithm baseStepSize``) where
present. That is everything ``cdpr-cosim export ssp`` writes. What the master cannot honour is refused with
one line naming the package (:class:`SspError`, exit status 2): nested systems, connections to the system's
own connectors, unresolved connections (an element or connector that does not exist), a resource missing
from the package, parameter types other than Real, parameter mappings.

:func:`~cdpr_cosim.ssp.run.run_ssp` runs it: every component opened as what its archive is (FMI 2.0 or 3.0
Co-Simulation, :func:`open_components`), the bindings applied as parameters before initialization, the
connections as given, Jacobi coupling by default
(what OSP libcosim and FMPy's ``simulate_ssp`` do; ``--algorithm`` chooses), the components in the order of
the SSD's elements; results.csv and run.json are written like a scenario's (run.json has an ``ssp`` entry:
the package, its SHA-256 and the settings), and ``cdpr-cosim replay`` reproduces the run.

The package is extracted once per content into the cache directory (``ssp-<sha256 prefix>/``); a package that
is refused leaves nothing there, and only the MAX_CACHED_PACKAGES most recently used extractions are kept
(with any used in the last CACHE_GRACE_S seconds).
"""

from __future__ import annotations

import hashlib
import math
import os
import shutil
import tempfile
import time
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

from cdpr_cosim.cache import cache_dir, ensure_cache_dir
from cdpr_cosim.cosim.connections import Connection
from cdpr_cosim.scenario.validation import ScenarioError
from cdpr_cosim.system.description import Instance, Link, SystemDescription, WiredSystem, instantiate

NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
      "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations"}
FMU_TYPES = (None, "application/x-fmu-sharedlibrary")


class SspError(ScenarioError):
    """An SSP package the master cannot run as it is: one line naming the package, exit status 2."""


@dataclass
class SspComponent:
    """One FMU component of the system: its ``name``, the extracted archive ``fmu``, the ``source`` it has in
    the package and the Real ``parameters`` its bindings give."""

    name: str
    fmu: Path
    source: str
    parameters: dict[str, float] = field(default_factory=dict)


@dataclass
class SspSystem:
    """What :func:`read_ssp` reads: ``path`` and ``sha256`` of the package, the system ``name``, components in
    SSD order, connections, start and stop time [s] (None where the package gives none) and the OSP step [s]."""

    path: Path
    sha256: str
    name: str
    components: list[SspComponent]
    connections: list[Connection]
    start_time: float
    stop_time: float | None
    step: float | None


#: the largest SSP package read [bytes]
MAX_SSP_BYTES = 4 * 2**30
#: extracted packages kept in the cache (the most recently used), and [s] how recent a use protects one more
MAX_CACHED_PACKAGES = 16
CACHE_GRACE_S = 3600.0
#: the most members a package may list
MAX_MEMBERS = 10_000
#: the largest SystemStructure.ssd or parameter set (.ssv) read [bytes]
MAX_XML_BYTES = 16 * 2**20
#: the largest member extracted, and all the members extracted together [bytes]
MAX_MEMBER_BYTES = 2**30
MAX_EXTRACTED_BYTES = 2 * 2**30


def _member_name(source: str) -> str | None:
    """The archive member a ``source`` attribute names (None: not a file inside the package)."""
    rel = source[len("file:"):] if source.startswith("file:") else source
    rel = rel[2:] if rel.startswith("./") else rel
    if "://" in rel or rel.startswith("/") or ".." in PurePosixPath(rel).parts:
        return None
    return rel


def _used_members(archive: zipfile.ZipFile, path: Path) -> list[zipfile.ZipInfo]:
    """The members the package uses: its SystemStructure.ssd and every file a ``source`` attribute in it names
    (components' FMUs, parameter sets), each bounded in size (a member the SSD does not name is never
    extracted, whatever it holds)."""
    infos = archive.infolist()
    if len(infos) > MAX_MEMBERS:
        raise SspError(f"{path}: {len(infos)} members; a package of at most {MAX_MEMBERS} is read")
    by_name = {}
    for info in infos:
        if info.filename.startswith("/") or ".." in PurePosixPath(info.filename).parts:
            raise SspError(f"{path}: member '{info.filename}' points outside the package")
        by_name[info.filename] = info
    ssd = by_name.get("SystemStructure.ssd")
    if ssd is None:
        raise SspError(f"{path}: not an SSP package (no SystemStructure.ssd)")
    if ssd.file_size > MAX_XML_BYTES:
        raise SspError(f"{path}: SystemStructure.ssd is {ssd.file_size} bytes; at most {MAX_XML_BYTES} are read")
    try:
        root = ET.fromstring(archive.read(ssd))
    except ET.ParseError as exc:
        raise SspError(f"{path}: SystemStructure.ssd: not XML ({exc})") from None
    used = [ssd]
    for element in root.iter():
        name = _member_name(element.get("source") or "")
        if name and name in by_name and by_name[name] not in used:
            used.append(by_name[name])
    total = 0
    for info in used:
        limit = MAX_XML_BYTES if info.filename.endswith((".ssd", ".ssv")) else MAX_MEMBER_BYTES
        if info.file_size > limit:
            raise SspError(f"{path}: member '{info.filename}' is {info.file_size} bytes; at most {limit} are "
                           "read")
        total += info.file_size
    if total > MAX_EXTRACTED_BYTES:
        raise SspError(f"{path}: the members the package uses hold {total} bytes; at most {MAX_EXTRACTED_BYTES} "
                       "are extracted")
    return used


def _extract(path: Path, sha256: str) -> Path:
    """The members the package uses (:func:`_used_members`), extracted into the cache once per content;
    SspError when it is not a zip archive or a bound is exceeded. A member's bytes are copied in chunks and
    never beyond its declared size (zipfile stops there and checks the CRC)."""
    target = cache_dir() / f"ssp-{sha256[:20]}"
    if (target / ".complete").is_file():
        return target
    ensure_cache_dir()
    tmp = Path(tempfile.mkdtemp(prefix="ssp-", dir=cache_dir()))
    try:
        with zipfile.ZipFile(path) as archive:
            for info in _used_members(archive, path):
                out = tmp / info.filename
                out.parent.mkdir(parents=True, exist_ok=True)
                with archive.open(info) as src, open(out, "wb") as dst:
                    shutil.copyfileobj(src, dst, 2**20)
        (tmp / ".complete").write_text(sha256)
    except zipfile.BadZipFile as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise SspError(f"{path}: not an SSP package (not a readable zip archive: {exc})") from None
    except OSError as exc:  # a full disk, say: nothing half-extracted stays in the cache
        shutil.rmtree(tmp, ignore_errors=True)
        raise SspError(f"{path}: cannot extract the package into {cache_dir()} ({exc.strerror or exc})") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    try:
        os.replace(tmp, target)
    except OSError:  # another process installed it first
        shutil.rmtree(tmp, ignore_errors=True)
    return target


def _file_sha256(path: Path) -> str:
    """The SHA-256 of a file, streamed (the file is never read whole)."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def _float(text: str | None, where: str) -> float | None:
    if text is None:
        return None
    try:
        value = float(text)
    except ValueError:
        raise SspError(f"{where}: '{text}' is not a number") from None
    if not math.isfinite(value):
        raise SspError(f"{where}: '{text}' is not a finite number")
    return value


def _resource(root: Path, source: str, where: str) -> Path:
    """A file named by a ``source`` attribute, inside the package (relative to its root)."""
    rel = _member_name(source)
    if rel is None:
        raise SspError(f"{where}: source '{source}' is not a file inside the package")
    path = root / rel
    if not path.is_file():
        raise SspError(f"{where}: resource '{source}' is missing from the package")
    return path


def _parameters(parameter_set: ET.Element, where: str, prefix: str) -> dict[str, float]:
    out = {}
    for p in parameter_set.findall("ssv:Parameters/ssv:Parameter", NS):
        name = p.get("name", "")
        if prefix and name.startswith(prefix):
            name = name[len(prefix):]
        real = p.find("ssv:Real", NS)
        if real is None:
            kind = next((child.tag.split("}")[-1] for child in p), "no value")
            raise SspError(f"{where}: parameter '{name}' is a {kind}; only Real parameters are supported")
        out[name] = _float(real.get("value"), f"{where}: parameter '{name}'")
    return out


def _bindings(comp: ET.Element, root: Path, where: str) -> dict[str, float]:
    values: dict[str, float] = {}
    for i, binding in enumerate(comp.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS)):
        here = f"{where}: ParameterBinding[{i}]"
        if binding.find("ssd:ParameterMapping", NS) is not None:
            raise SspError(f"{here}: parameter mappings are not supported")
        prefix = binding.get("prefix", "")
        source = binding.get("source")
        if source is not None:
            path = _resource(root, source, here)
            try:
                parameter_set = ET.parse(path).getroot()
            except ET.ParseError as exc:
                raise SspError(f"{here}: {source}: not a parameter set ({exc})") from None
        else:
            parameter_set = binding.find("ssd:ParameterValues/ssv:ParameterSet", NS)
            if parameter_set is None:
                raise SspError(f"{here}: neither a source nor inline parameter values")
        values.update(_parameters(parameter_set, here, prefix))
    return values


def read_ssp(path: Path) -> SspSystem:
    """Read an SSP package (see the module docstring); SspError for what cannot be run."""
    path = Path(path)
    if not path.is_file():
        raise SspError(f"{path}: SSP file does not exist")
    size = path.stat().st_size
    if size > MAX_SSP_BYTES:
        raise SspError(f"{path}: {size} bytes; an SSP package of at most {MAX_SSP_BYTES} bytes is read")
    try:
        if not zipfile.is_zipfile(path):  # read from its end: refused before the whole file is hashed
            raise SspError(f"{path}: not an SSP package (not a zip archive)")
        sha256 = _file_sha256(path)
    except OSError as exc:
        raise SspError(f"{path}: cannot read the package ({exc.strerror or exc})") from None
    root = _extract(path, sha256)
    try:
        return _read_extracted(path, sha256, root)
    except SspError:  # a refused package leaves nothing in the cache
        shutil.rmtree(root, ignore_errors=True)
        raise


def _prune_cache(keep: Path) -> None:
    """Keep the :data:`MAX_CACHED_PACKAGES` most recently used extractions (``keep``, just used, among them),
    and any used within the last :data:`CACHE_GRACE_S` seconds (another process may be reading it)."""
    now = time.time()
    try:
        os.utime(keep)
        entries = [(p.stat().st_mtime, p) for p in cache_dir().glob("ssp-*") if p.is_dir() and p != keep]
    except OSError:
        return
    entries.sort(reverse=True)
    for mtime, old in entries[MAX_CACHED_PACKAGES - 1:]:
        if now - mtime > CACHE_GRACE_S:
            shutil.rmtree(old, ignore_errors=True)


def _read_extracted(path: Path, sha256: str, root: Path) -> SspSystem:
    """The package's system from its extraction ``root`` (see :func:`read_ssp`)."""
    _prune_cache(root)
    ssd_path = root / "SystemStructure.ssd"
    if not ssd_path.is_file():
        raise SspError(f"{path}: not an SSP package (no SystemStructure.ssd)")
    try:
        ssd = ET.parse(ssd_path).getroot()
    except ET.ParseError as exc:
        raise SspError(f"{path}: SystemStructure.ssd: not XML ({exc})") from None
    system = ssd.find("ssd:System", NS)
    if system is None:
        raise SspError(f"{path}: SystemStructure.ssd has no System")
    where = f"{path}: system '{system.get('name', '')}'"
    components = []
    for element in system.find("ssd:Elements", NS) if system.find("ssd:Elements", NS) is not None else []:
        tag = element.tag.split("}")[-1]
        name = element.get("name", "")
        if tag == "System":
            raise SspError(f"{where}: element '{name}' is a nested system; nested systems are not supported")
        if tag != "Component":
            raise SspError(f"{where}: element '{name}' is a {tag}; only FMU components are supported")
        if element.get("type") not in FMU_TYPES:
            raise SspError(f"{where}: component '{name}' has type {element.get('type')}; only FMUs are supported")
        here = f"{where}: component '{name}'"
        source = element.get("source")
        if not source:
            raise SspError(f"{here}: no source")
        components.append(SspComponent(name, _resource(root, source, here), source, _bindings(element, root, here)))
    if not components:
        raise SspError(f"{where}: no components")
    names = {c.name for c in components}
    if len(names) != len(components):
        raise SspError(f"{where}: two components have the same name")
    connections = []
    for i, conn in enumerate(system.findall("ssd:Connections/ssd:Connection", NS)):
        a, ca, b, cb = (conn.get(k) for k in ("startElement", "startConnector", "endElement", "endConnector"))
        here = f"{where}: connection[{i}] {a}.{ca} -> {b}.{cb}"
        if a is None or b is None:
            raise SspError(f"{here}: connections to the system's own connectors are not supported")
        for element in (a, b):
            if element not in names:
                raise SspError(f"{here}: unresolved: no component '{element}'")
        connections.append(Connection(a, ca, b, cb))
    experiment = ssd.find("ssd:DefaultExperiment", NS)
    start = stop = step = None
    if experiment is not None:
        start = _float(experiment.get("startTime"), f"{path}: DefaultExperiment startTime")
        stop = _float(experiment.get("stopTime"), f"{path}: DefaultExperiment stopTime")
        fixed = experiment.find("ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm", NS)
        if fixed is not None:
            step = _float(fixed.get("baseStepSize"), f"{path}: osp:FixedStepAlgorithm baseStepSize")
    return SspSystem(path, sha256, ssd.get("name") or system.get("name", "ssp"), components, connections,
                     start or 0.0, stop, step)


def ssp_description(ssp: SspSystem) -> SystemDescription:
    """The package as a system description: its components with their bindings as start values (each a user
    file, checked when opened), its connections as links, and no same-name wiring (SSP wires explicitly)."""
    instances = tuple(Instance(c.name, c.fmu, dict(c.parameters), label=f"component '{c.name}'", shown=c.source)
                      for c in ssp.components)
    links = tuple(Link(c.src, c.src_var, c.dst, c.dst_var, label="unresolved connection") for c in ssp.connections)
    return SystemDescription(instances, links, wire_by_name=False, source=str(ssp.path))


def open_components(ssp: SspSystem) -> WiredSystem:
    """Every component opened and parameterized, the connections checked against their variables
    (:func:`~cdpr_cosim.system.description.instantiate` of :func:`ssp_description`); SspError when refused."""
    try:
        return instantiate(ssp_description(ssp))
    except SspError:
        raise
    except ScenarioError as exc:
        raise SspError(str(exc)) from None
