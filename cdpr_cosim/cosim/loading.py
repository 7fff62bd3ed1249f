"""Opening any FMU archive as a component: FMI 2.0 or 3.0, Co-Simulation or Model Exchange.

:func:`open_component` reads the archive's model description, checks that it is a version the master runs,
that it has the interface asked for, and that its binary is of the FMI version the model description claims
(an FMI 2.0 binary exports ``fmi2GetVersion``, an FMI 3.0 one ``fmi3GetVersion``, each returning its
version), then opens the class for it: :class:`~.component.Component` (FMI 2.0 Co-Simulation),
:class:`~.component3.Fmi3Slave` (FMI 3.0 Co-Simulation) or :class:`~.model_exchange.ModelExchangeComponent`
(either version's Model Exchange, integrated by the master). Everything refused raises
:class:`FmuInterfaceError` with one line naming the instance and the file.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

from fmpy import platform, platform_tuple, sharedLibraryExtension

from cdpr_cosim.cosim.binary_check import BinaryError, check_shared_library
from cdpr_cosim.cosim.component import FMI_VERSIONS, INTERFACES, Component, FmuComponent, file_sha256, unpacked

LABELS = {"co-simulation": "Co-Simulation", "model-exchange": "Model Exchange"}


class FmuInterfaceError(ValueError):
    """An FMU that cannot be run the way it was asked for (version, interface, binary)."""


def describe(name: str, path: Path) -> tuple[str, list[str]]:
    """The archive's FMI version and its interfaces (``co-simulation``, ``model-exchange``)."""
    path = Path(path)
    md = unpacked(path, file_sha256(path)).model_description
    interfaces = [i for i, part in zip(INTERFACES, (md.coSimulation, md.modelExchange), strict=True)
                  if part is not None]
    return md.fmiVersion, interfaces


def check_binary_version(name: str, path: Path, binary: Path, claimed: str) -> None:
    """Refuse a binary whose FMI functions are not of the version the model description claims."""
    if not binary.is_file():
        return  # the FMU class reports a missing binary
    try:
        check_shared_library(binary)  # never load a damaged binary (a truncated one dies of SIGBUS)
    except BinaryError:
        return  # the FMU class reports it
    try:
        lib = ctypes.CDLL(str(binary))
    except OSError:
        return  # nor can it be loaded: the FMU class reports it with the loader's message
    major = claimed.split(".")[0]
    other = "3" if major == "2" else "2"
    get_version = getattr(lib, f"fmi{major}GetVersion", None)
    if get_version is None:
        found = f"an FMI {other}.0 binary" if hasattr(lib, f"fmi{other}GetVersion") else "no FMI binary"
        raise FmuInterfaceError(f"{name}: {path}: modelDescription.xml claims FMI {claimed}, but its binary "
                                f"{binary.name} is {found} (no fmi{major}GetVersion)")
    get_version.restype = ctypes.c_char_p
    get_version.argtypes = []
    reported = (get_version() or b"").decode(errors="replace")
    if reported.split(".")[0] != major:
        raise FmuInterfaceError(f"{name}: {path}: modelDescription.xml claims FMI {claimed}, but its binary "
                                f"reports FMI {reported}")


def open_component(name: str, path: Path, interface: str = "co-simulation",
                   integrator: object | None = None) -> FmuComponent:
    """Open instance ``name`` of the FMU archive ``path`` through ``interface`` ("co-simulation" or
    "model-exchange"; ``integrator``: the :class:`~.model_exchange.Integrator` for the latter)."""
    path = Path(path)
    if interface not in INTERFACES:
        raise FmuInterfaceError(f"{name}: interface '{interface}' is not one of {', '.join(INTERFACES)}")
    version, interfaces = describe(name, path)
    if version not in FMI_VERSIONS:
        raise FmuInterfaceError(f"{name}: {path} is an FMI {version} FMU; the master runs FMI "
                                f"{' and '.join(FMI_VERSIONS)}")
    if interface not in interfaces:
        if not interfaces:
            raise FmuInterfaceError(f"{name}: {path} declares neither Co-Simulation nor Model Exchange")
        raise FmuInterfaceError(f"{name}: {path} has no {LABELS[interface]} interface (only "
                                f"{' and '.join(LABELS[i] for i in interfaces)}): use interface = \"{interfaces[0]}\"")
    md = unpacked(path, file_sha256(path)).model_description
    part = md.coSimulation if interface == "co-simulation" else md.modelExchange
    folder = platform_tuple if version == "3.0" else platform
    binary = Path(unpacked(path, file_sha256(path)).unzip_dir) / "binaries" / folder / (
        part.modelIdentifier + sharedLibraryExtension)
    check_binary_version(name, path, binary, version)
    if interface == "model-exchange":
        from cdpr_cosim.cosim.model_exchange import Fmi2ModelExchange, Fmi3ModelExchange

        return (Fmi3ModelExchange if version == "3.0" else Fmi2ModelExchange)(name, path, integrator)
    if version == "3.0":
        from cdpr_cosim.cosim.component3 import Fmi3Slave

        return Fmi3Slave(name, path)
    return Component(name, path)
