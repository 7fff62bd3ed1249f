"""Turn an FMU's variable table and C sources into an FMI 2.0 archive, with a content-addressed cache.

``build_fmu(name, out)`` generates ``modelDescription.xml`` and ``model_vars.h`` from
``fmus/<dir>/variables.toml``, compiles the shared wrapper, the model core and the model file with the
machine's C compiler into ``binaries/<platform>/<model_identifier>.so``, and zips them together with
``sources/`` (everything needed to rebuild the binary). ``fmu_path(name)`` does the same into a cache keyed
by the hash of everything that goes into the archive, so callers never have to build by hand. A cache entry is
installed atomically and sealed with its SHA-256 (:func:`cdpr_cosim.cache.install`) and used only while its
seal matches (:func:`cdpr_cosim.cache.verified`): a truncated or damaged archive is rebuilt, never loaded.
Everything is staged, compiled and zipped in a private directory (:func:`cdpr_cosim.cache.build_dir`) beside
where the archive goes (the cache, or ``out``'s directory), the compiler's temporary files included; it is
removed whatever happens (a full disk, Ctrl-C), and an archive is written to a temporary name and renamed.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import zipfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import fmpy

from cdpr_cosim.cache import build_dir, cache_dir, ensure_cache_dir, extra_cflags, install, run_compiler, verified
from cdpr_cosim.errors import UserError
from cdpr_cosim.fmu.c_header import c_header, c_header3
from cdpr_cosim.fmu.catalog import SOURCE_DIRS
from cdpr_cosim.fmu.model_description import guid_for, model_description_xml
from cdpr_cosim.fmu.model_description3 import build_description_xml, instantiation_token, model_description3_xml
from cdpr_cosim.fmu.variables import ModelSpec, load_table

if TYPE_CHECKING:
    from cdpr_cosim.model.equilibrium import Equilibrium
    from cdpr_cosim.model.geometry import Geometry

COMMON_HEADERS = ("fmi_vars.h", "fmu_instance.h", "fmu_core.h", "cdpr_model.h", "cdpr_linalg.h", "cdpr_internal.h",
                  "cdpr_params.h")
COMMON_SOURCES = ("fmi2_wrapper.c", "fmu_core.c")
#: the FMI 3.0 wrapper: the API these FMUs provide, the functions they do not (each only refuses the call), and
#: the internal header the two share (state bits, the allowed-state check)
FMI3_HEADERS = ("fmi3_internal.h",)
FMI3_SOURCES = ("fmi3_wrapper.c", "fmi3_unsupported.c", "fmu_core.c")
FMI_VERSIONS = ("2.0", "3.0")
#: -O3: the model code's fixed-size loops are unrolled and vectorized (a quarter fewer instructions per plant
#: doStep than -O2, same results bit for bit: ISO C99 keeps every floating-point operation as written)
CFLAGS = ("-std=c99", "-O3", "-fPIC", "-shared", "-fvisibility=hidden", "-Wall", "-Wextra", "-Werror",
          "-Wl,--no-undefined", "-static-libgcc")


class BuildError(UserError, RuntimeError):
    """Building an FMU failed, or cannot be done as asked; the message says which step and why (the command
    line reports it as a refused request, exit status 2)."""


def fmus_root() -> Path:
    """The fmus/ source tree: beside the package in a checkout, or installed as package data."""
    here = Path(__file__).resolve().parent.parent
    for candidate in (here.parent / "fmus", here / "fmu_sources"):
        if (candidate / "common" / "fmi2_wrapper.c").is_file():
            return candidate
    raise BuildError(f"cannot find the FMU sources (fmus/) next to {here}")


def fmi_headers_dir() -> Path:
    """The FMI 2.0 and 3.0 standard headers, as FMPy ships them (only the wrapper of each version includes
    its own)."""
    return Path(fmpy.__file__).resolve().parent / "c-code"


#: the rigid plant: generated per number of cables (its table expanded, -DCDPR_NCABLES=n)
PER_ROBOT = "cdpr_plant"
#: the FMUs generated per number of cables: the rigid plant, the elastic-cable plant, the sensors and the
#: estimator (the others have 4)
PER_ROBOT_FMUS = (PER_ROBOT, "cdpr_plant_elastic", "cdpr_sensors", "cdpr_estimator")


def load_spec(name: str, ncables: int = 4) -> ModelSpec:
    """The variable table of FMU ``name``, expanded for ``ncables`` cables (other than 4: those of
    :data:`PER_ROBOT_FMUS` only)."""
    if name not in SOURCE_DIRS:
        raise BuildError(f"unknown FMU '{name}'; known: {', '.join(SOURCE_DIRS)}")
    if ncables != 4 and name not in PER_ROBOT_FMUS:
        raise BuildError(f"{name}: only {', '.join(PER_ROBOT_FMUS)} are generated for {ncables} cables (the "
                         "others have 4)")
    return load_table(fmus_root() / SOURCE_DIRS[name] / "variables.toml", ncables)


def cable_defines(spec: ModelSpec) -> tuple[str, ...]:
    """The compiler's definitions of a spec: ``-DCDPR_NCABLES=n`` for n other than the sources' default 4."""
    return () if spec.ncables == 4 else (f"-DCDPR_NCABLES={spec.ncables}",)


def resolve_starts(spec: ModelSpec, overrides: Mapping[str, float] | None = None, geometry: Geometry | None = None,
                   equilibrium: Equilibrium | None = None) -> dict[str, float]:
    """Every declared start value as a number: literal ones, ``"geometry"`` ones from ``geometry`` (default: the
    default preset), ``"equilibrium"`` ones from ``equilibrium`` (default: the static equilibrium at
    ``spec.equilibrium_at``). ``overrides`` (name -> value) replace start values; geometry overrides also move
    the equilibrium that is computed."""
    from cdpr_cosim.model.equilibrium import require_equilibrium
    from cdpr_cosim.model.geometry import DEFAULT_PRESET, preset

    overrides = dict(overrides or {})
    variables = spec.by_name()
    for key in overrides:
        if key not in variables:
            raise BuildError(f"{spec.model_identifier}: no variable '{key}'")
        if variables[key].causality not in ("parameter", "input"):
            raise BuildError(f"{spec.model_identifier}: '{key}' is a {variables[key].causality}; "
                             "only parameters and inputs have start values")
    geometry = preset(DEFAULT_PRESET) if geometry is None else geometry
    geometry_values = geometry.fmu_parameters()
    geometry_overrides = {k: v for k, v in overrides.items() if k in geometry_values}
    if geometry_overrides:
        geometry = geometry.with_parameters(geometry_overrides)
        geometry_values = geometry.fmu_parameters()
    equilibrium_values: dict[str, float] = {}
    if any(v.start in ("equilibrium", "equilibrium_rest_length") for v in spec.variables):
        eq = equilibrium
        if eq is None:
            x, y, z, gamma = spec.equilibrium_at
            eq = require_equilibrium(geometry, x, y, z, gamma)
        else:
            x, y, z, gamma = (float(eq.pose[k]) for k in (0, 1, 2, 5))
        for name, value in zip(("x_des", "y_des", "z_des", "gamma_des"), (x, y, z, gamma), strict=True):
            equilibrium_values[name] = float(value)
        pose_names = ("x", "y", "z", "alpha", "beta", "gamma")
        for name, value in zip(pose_names, eq.pose, strict=True):
            equilibrium_values[name] = equilibrium_values[f"{name}0"] = float(value)
        equilibrium_values.update({f"tension[{i + 1}]": float(t) for i, t in enumerate(eq.tensions)})
        equilibrium_values.update(_equilibrium_chords(geometry, eq))
        # the cable lengths there, as the sensors' and the estimator's length inputs start
        for i in range(len(eq.tensions)):
            chord = equilibrium_values[f"chord[{i + 1}]"]
            equilibrium_values[f"encoder_length[{i + 1}]"] = equilibrium_values[f"cable_length[{i + 1}]"] = chord
    starts: dict[str, float] = {}
    for var in spec.variables:
        if var.start is None or var.start == "equilibrium_rest_length":
            continue
        if var.start == "geometry":
            value = geometry_values.get(var.name)
        elif var.start == "equilibrium":
            value = equilibrium_values.get(var.name)
        else:
            value = float(var.start)
        if value is None:
            raise BuildError(f"{spec.model_identifier}: no {var.start} value for '{var.name}'")
        starts[var.name] = float(overrides.get(var.name, value))
    _refuse_catenary_defaults(spec, starts, overrides)
    for var in spec.variables:  # after the stiffnesses they depend on (overrides included)
        if var.start == "equilibrium_rest_length":
            starts[var.name] = float(overrides.get(var.name, _rest_length(spec, var.name, starts, equilibrium_values)))
    return {var.name: starts[var.name] for var in spec.variables if var.name in starts}


def _refuse_catenary_defaults(spec: ModelSpec, starts: Mapping[str, float], overrides: Mapping[str, float]) -> None:
    """A catenary cable (``linear_density[i]`` > 0) rests at other rest lengths and angles than the straight
    cables' equilibrium start values: refused unless the rest lengths and the start pose are given too."""
    dense = [k for k, v in starts.items() if k.startswith("linear_density[") and v > 0.0]
    needed = [v.name for v in spec.variables if v.start == "equilibrium_rest_length" or
              (v.start == "equilibrium" and v.name.endswith("0"))]
    if dense and not all(name in overrides for name in needed):
        raise BuildError(f"{spec.model_identifier}: {dense[0]} > 0 (a catenary cable) has its own static start; "
                         "export it with 'cdpr-cosim export plant --robot FILE' ([cables] model = \"catenary\")")


def _equilibrium_chords(geometry: Geometry, eq: Equilibrium) -> dict[str, float]:
    """``"chord[i]"`` -> the cable lengths L_i [m] at the equilibrium pose (for ``"equilibrium_rest_length"``)."""
    from cdpr_cosim.model.dynamics import cable_lengths

    return {f"chord[{i + 1}]": float(L) for i, L in enumerate(cable_lengths(geometry, eq.pose))}


def _rest_length(spec: ModelSpec, name: str, starts: Mapping[str, float], eq: Mapping[str, float]) -> float:
    """The ``"equilibrium_rest_length"`` start value of ``rest_length[i]``: EA_i L_i / (EA_i + T_i) [m], the rest
    length at which cable i of stiffness EA_i = ``stiffness[i]`` [N] pulls the rigid static-equilibrium tension
    T_i [N] at the equilibrium chord length L_i [m], so that the start pose is an elastic equilibrium too."""
    index = name[name.index("[") + 1:name.index("]")] if name.startswith("rest_length[") else None
    stiffness = starts.get(f"stiffness[{index}]")
    if index is None or stiffness is None or f"tension[{index}]" not in eq:
        raise BuildError(f"{spec.model_identifier}: '{name}': an 'equilibrium_rest_length' start needs a "
                         "rest_length[i] with a stiffness[i] of cable i")
    if not stiffness > 0.0:
        raise BuildError(f"{spec.model_identifier}: stiffness[{index}] = {stiffness:g} N must be > 0")
    tension = eq[f"tension[{index}]"]
    return stiffness * eq[f"chord[{index}]"] / (stiffness + tension)


def _source_files(spec: ModelSpec, wrapper: tuple[str, ...] = COMMON_SOURCES) -> list[tuple[str, Path]]:
    root = fmus_root()
    files = [(n, root / "common" / n) for n in COMMON_HEADERS + wrapper]
    files += [(n, root / "common" / n) for n in spec.common_sources]
    files += [(n, spec.directory / n) for n in spec.sources]
    for _, path in files:
        if not path.is_file():
            raise BuildError(f"{spec.model_identifier}: source file {path} is missing")
    return files


def stage(spec: ModelSpec, starts: dict[str, float], directory: Path) -> None:
    """Write the unzipped FMU (without binaries) to ``directory``: modelDescription.xml and sources/."""
    sources = directory / "sources"
    sources.mkdir(parents=True)
    files = _source_files(spec)
    for name, path in files:
        shutil.copyfile(path, sources / name)
    guid = guid_for(spec, starts)
    (sources / "model_vars.h").write_text(c_header(spec, starts, guid))
    c_files = [n for n, _ in files if n.endswith(".c")]
    (directory / "modelDescription.xml").write_text(model_description_xml(spec, starts, c_files))


def stage3(spec: ModelSpec, starts: dict[str, float], directory: Path) -> None:
    """Write the unzipped FMI 3.0 FMU (without binaries): modelDescription.xml, sources/ with
    buildDescription.xml and the FMI 3.0 wrapper instead of the FMI 2.0 one. The model contract
    (fmu_instance.h) is version-free, so the sources build with an importer's FMI 3.0 headers alone."""
    sources = directory / "sources"
    sources.mkdir(parents=True)
    files = _source_files(spec, FMI3_HEADERS + FMI3_SOURCES)
    for name, path in files:
        shutil.copyfile(path, sources / name)
    token = instantiation_token(spec, starts)
    (sources / "model_vars.h").write_text(c_header3(spec, starts, token))
    c_files = [n for n, _ in files if n.endswith(".c")]
    (sources / "buildDescription.xml").write_text(build_description_xml(spec.model_identifier, c_files,
                                                                        cable_defines(spec)))
    (directory / "modelDescription.xml").write_text(model_description3_xml(spec, starts))


def binary_platform(fmi_version: str = "2.0") -> str:
    """The binaries/ folder name: ``linux64`` style for FMI 2.0, ``x86_64-linux`` style for FMI 3.0."""
    return fmpy.platform_tuple if fmi_version == "3.0" else fmpy.platform


def stage_version(spec: ModelSpec, starts: dict[str, float], directory: Path, fmi_version: str = "2.0") -> None:
    """:func:`stage` (FMI 2.0) or :func:`stage3` (FMI 3.0)."""
    if fmi_version not in FMI_VERSIONS:
        raise BuildError(f"FMI version '{fmi_version}' is not one of {', '.join(FMI_VERSIONS)}")
    (stage3 if fmi_version == "3.0" else stage)(spec, starts, directory)


def compiler() -> str:
    cc = os.environ.get("CC", "cc")
    if shutil.which(cc) is None:
        raise BuildError(f"no C compiler '{cc}' on PATH: install gcc (or set CC) to build the FMUs")
    return cc


def compile_binary(directory: Path, model_identifier: str, platform: str | None = None,
                   defines: tuple[str, ...] = ()) -> Path:
    """Compile ``directory/sources/*.c`` into ``directory/binaries/<platform>/<id>.so`` (``defines``: further
    ``-D`` flags, :func:`cable_defines`); the compiler's temporary files go to a private directory beside
    ``directory``, removed afterwards."""
    sources = directory / "sources"
    target = directory / "binaries" / (platform or fmpy.platform) / f"{model_identifier}{fmpy.sharedLibraryExtension}"
    target.parent.mkdir(parents=True, exist_ok=True)
    c_files = sorted(str(p) for p in sources.glob("*.c"))
    command = [compiler(), *CFLAGS, *extra_cflags(), *defines, f"-I{sources}", f"-I{fmi_headers_dir()}", *c_files,
               "-lm", "-o", str(target)]
    with build_dir(directory.parent) as scratch:
        result = run_compiler(command, scratch)
    if result.returncode != 0:
        lines = result.stderr.strip().splitlines()
        first = next((ln for ln in lines if "error" in ln.lower()),
                     lines[0] if lines else f"status {result.returncode}")
        raise BuildError(f"compiling {model_identifier} failed: {first.strip()}"
                         + (f" (and {len(lines) - 1} more lines)" if len(lines) > 1 else ""))
    return target


def zip_dir(directory: Path, out: Path) -> None:
    """Zip the tree ``directory`` into ``out`` reproducibly (sorted, fixed dates and modes), atomically: into a
    temporary file beside ``out``, flushed to disk, then renamed over it; the temporary file never outlives a
    failure (a full disk, say), and ``out`` is either the old file or the complete new one. A failure to write
    raises BuildError naming ``out``."""
    tmp = out.with_name(f".{out.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as fh:
            with zipfile.ZipFile(fh, "w", zipfile.ZIP_DEFLATED) as archive:
                for path in sorted(directory.rglob("*")):
                    if path.is_file():
                        info = zipfile.ZipInfo(path.relative_to(directory).as_posix(),
                                               date_time=(2020, 1, 1, 0, 0, 0))
                        info.compress_type = zipfile.ZIP_DEFLATED
                        info.external_attr = 0o644 << 16
                        archive.writestr(info, path.read_bytes())
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, out)
    except OSError as exc:
        raise BuildError(f"{out}: cannot write the archive ({exc.strerror or exc})") from None
    finally:
        tmp.unlink(missing_ok=True)


@contextlib.contextmanager
def _disk_errors(what: str) -> Iterator[None]:
    """An OSError while staging, compiling or zipping (a full disk, an unwritable temporary directory) as a
    one-line BuildError naming ``what``; the temporary directories are removed by their context managers."""
    try:
        yield
    except UserError:
        raise
    except OSError as exc:
        raise BuildError(f"{what}: cannot build ({exc.strerror or exc}{f': {exc.filename}' if exc.filename else ''})"
                         ) from None


def _cached_build(unzipped: Path, target: Path, model_identifier: str, platform: str | None = None,
                  defines: tuple[str, ...] = ()) -> Path:
    """The cache entry ``target``: used as it is when its seal matches; otherwise the staged FMU ``unzipped``
    is compiled and zipped in a temporary directory and installed (atomically, sealed) over whatever was there."""
    if verified(target):
        return target
    ensure_cache_dir()
    compile_binary(unzipped, model_identifier, platform, defines)
    archive = unzipped.parent / target.name
    zip_dir(unzipped, archive)
    try:
        install(archive.read_bytes(), target)
    except OSError as exc:
        raise BuildError(f"{target}: cannot install the FMU in the cache ({exc.strerror or exc})") from None
    return target


def _cache_build_dir() -> contextlib.AbstractContextManager[Path]:
    """A private build directory in the cache directory (created if needed; CacheError when it cannot be), or,
    when the cache is read-only (its verified entries still usable), in the system's temporary directory."""
    place = ensure_cache_dir()
    return build_dir(place if os.access(place, os.W_OK | os.X_OK) else None)


def _content_hash(directory: Path, defines: tuple[str, ...] = ()) -> str:
    digest = hashlib.sha256()
    for path in sorted(directory.rglob("*")):
        if path.is_file():
            digest.update(path.relative_to(directory).as_posix().encode())
            digest.update(path.read_bytes())
    digest.update(" ".join((compiler(), *CFLAGS, *extra_cflags(), *defines)).encode())
    return digest.hexdigest()


def build_fmu(name: str, out: Path, overrides: Mapping[str, float] | None = None, fmi_version: str = "2.0") -> Path:
    """Build FMU ``name`` (``cdpr_plant`` ...) to the archive ``out``; ``overrides`` replace start values;
    ``fmi_version`` "2.0" or "3.0"."""
    spec = load_spec(name)
    starts = resolve_starts(spec, overrides)
    out = Path(out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BuildError(f"{out}: cannot create its directory ({exc.strerror or exc})") from None
    if out.is_dir():
        raise BuildError(f"{out}: is a directory; give the archive's file name")
    with _disk_errors(str(out)), build_dir(out.parent) as tmp:
        unzipped = tmp / "fmu"
        stage_version(spec, starts, unzipped, fmi_version)
        compile_binary(unzipped, spec.model_identifier, binary_platform(fmi_version), cable_defines(spec))
        zip_dir(unzipped, out)
    return out


def fmu_path(name: str, overrides: Mapping[str, float] | None = None, fmi_version: str = "2.0") -> Path:
    """The archive of FMU ``name``, built on first use and cached by the hash of its sources and tables (a
    sealed cache entry, rebuilt when it is missing, truncated or damaged)."""
    spec = load_spec(name)
    return cached_fmu(name, spec, resolve_starts(spec, overrides), fmi_version)


def cached_fmu(name: str, spec: ModelSpec, starts: dict[str, float], fmi_version: str = "2.0") -> Path:
    """The cached archive of ``spec`` with ``starts`` (:func:`fmu_path`'s cache; ``name`` begins the file name)."""
    defines = cable_defines(spec)
    with _disk_errors(name), _cache_build_dir() as tmp:
        unzipped = tmp / "fmu"
        stage_version(spec, starts, unzipped, fmi_version)
        key = _content_hash(unzipped, defines)[:20]
        return _cached_build(unzipped, cache_dir() / f"{name}-{key}.fmu", spec.model_identifier,
                             binary_platform(fmi_version), defines)


def build_all(out_dir: Path) -> list[Path]:
    """Build every FMU the project has into ``out_dir``."""
    return [build_fmu(name, Path(out_dir) / f"{name}.fmu") for name, directory in SOURCE_DIRS.items()
            if (fmus_root() / directory / "variables.toml").is_file()]


def fmu_path_from(table: Path, overrides: Mapping[str, float] | None = None) -> Path:
    """The FMI 2.0 archive of the FMU declared by an arbitrary ``variables.toml`` (a test double outside
    fmus/, say), built with the project's wrapper and common headers and cached like :func:`fmu_path`."""
    from cdpr_cosim.fmu.variables import VariableTableError

    try:
        spec = load_table(Path(table))
    except (VariableTableError, KeyError) as exc:
        raise BuildError(f"{table}: {exc}") from None
    starts = resolve_starts(spec, overrides)
    with _disk_errors(spec.model_identifier), _cache_build_dir() as tmp:
        unzipped = tmp / "fmu"
        stage(spec, starts, unzipped)
        return _cached_build(unzipped, cache_dir() / f"{spec.model_identifier}-{_content_hash(unzipped)[:20]}.fmu",
                             spec.model_identifier)
