"""Write FMUs (FMI 2.0 co-simulation, built with pythonfmu) of an mmftc controller or plant.

    export_controller_fmu("mmftcs", "mmftcs.fmu", params={"horizon": 3})
    export_plant_fmu("plant.fmu", preset="ddev-midsize")

The FMU carries a small Python module (the settings) and pythonfmu's binary; it runs in the
host's Python, which must have mmftc installed (docs/interop.md).  The variables are listed
in ``mmftc.interop.slaves``.  The file is written atomically (a temporary file beside it, then
a rename).  ``out`` is checked before any work (``mmftc.atomic.check_output_file``: not empty,
not a folder, its folder writable, made if missing; the name ends in ``.fmu``), and a file
already there is replaced only with ``force`` (otherwise a ``UserInputError``, the old file as
it was).
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import tempfile
from pathlib import Path

from mmftc.errors import UserInputError

CONTROLLER_CLASS = "MmftcController"
PLANT_CLASS = "MmftcPlant"

_TEMPLATE = '''"""An FMU written by mmftc export-fmu; needs mmftc installed in the host's Python."""
import json

from mmftc.interop.slaves import {base}

CONFIG = json.loads({config!r})

# pythonfmu 0.7's binary releases one reference to this module's globals each time it makes an
# instance (findClass decrefs the borrowed module dict): give one back per instance, or the
# second instance in a process would find the globals freed
_GLOBALS_REFS = []


def _keep_globals():
    _GLOBALS_REFS.append(globals())


class {cls}({base}):
    config = CONFIG

    def __init__(self, **kwargs):
        _keep_globals()
        super().__init__(**kwargs)
'''


def _require():
    try:
        import pythonfmu  # noqa: F401
    except ImportError:
        raise UserInputError("export-fmu needs pythonfmu: pip install 'mmftc[fmi]' "
                             "(or pip install pythonfmu)") from None


def check_fmu_out(out: str | os.PathLike, force: bool = False) -> Path:
    """The FMU file to write, checked before any work: not empty, ends in .fmu, not a folder, its
    folder writable (made if missing, as ``run --out``), and not an existing file unless ``force``."""
    from mmftc.atomic import check_output_file
    if out is None or str(out).strip() == "":
        raise UserInputError("--out is empty: give the FMU file to write (a name ending in .fmu)")
    p = Path(out)
    if p.suffix != ".fmu":
        raise UserInputError(f"--out {str(p)!r}: an FMU file name must end in .fmu")
    check_output_file(p, "--out")
    if (p.exists() or p.is_symlink()) and not force:
        raise UserInputError(f"--out {p} already exists: give --force to replace it, or choose another file name")
    return p


def _place(partial: Path, out: Path, force: bool) -> None:
    """Move the finished FMU into place atomically; without ``force`` never over a file (one
    that appeared while the FMU was built included)."""
    if force:
        os.replace(partial, out)
        return
    try:
        os.link(partial, out)           # atomic, and fails if ``out`` exists
    except FileExistsError:
        raise UserInputError(f"--out {out} appeared while the FMU was built: nothing written "
                             "(give --force to replace it)") from None
    except OSError:                     # a file system without hard links
        if out.exists() or out.is_symlink():
            raise UserInputError(f"--out {out} appeared while the FMU was built: nothing written "
                                 "(give --force to replace it)") from None
        os.replace(partial, out)


def _build(out: str | os.PathLike, base: str, cls: str, config: dict, force: bool = False) -> Path:
    """Write the FMU to ``out`` (checked by ``check_fmu_out`` first)."""
    _require()
    from pythonfmu import FmuBuilder

    out = check_fmu_out(out, force)
    blob = json.dumps(config, sort_keys=True)
    # a module name of its own per settings: two FMUs in one process never share a module
    module = f"mmftc_fmu_{hashlib.sha256((cls + blob).encode()).hexdigest()[:12]}"
    saved_path, saved_modules = list(sys.path), set(sys.modules)
    with tempfile.TemporaryDirectory(prefix="mmftc-fmu-") as tmp:
        script = Path(tmp) / f"{module}.py"
        script.write_text(_TEMPLATE.format(base=base, config=blob, cls=cls))
        partial = out.parent / f".{out.name}.{os.getpid()}.partial.fmu"
        try:
            FmuBuilder.build_FMU(script, dest=partial, needsExecutionTool="true",
                                 canHandleVariableCommunicationStepSize="true",
                                 canBeInstantiatedOnlyOncePerProcess="false")
            _place(partial, out, force)
        except OSError as e:            # the folder became unwritable, the disk is full...
            names = {str(Path(n).absolute()) for n in (e.filename, e.filename2) if n}
            if names and not names & {str(partial.absolute()), str(out.absolute())}:
                raise                   # not the FMU file: a fault of the build, not of --out
            raise UserInputError(f"--out {out}: cannot write there ({e.strerror or type(e).__name__}): "
                                 "nothing written") from None
        finally:
            if partial.exists():
                partial.unlink()
            sys.path[:] = saved_path
            for m in set(sys.modules) - saved_modules:
                if m == module:
                    del sys.modules[m]
    return out


def _vehicle_config(preset: str, surface: str) -> dict:
    from mmftc.params import vehicle_preset
    veh = vehicle_preset(preset, surface)       # an unknown name is a UserInputError here
    return {"preset": preset, "surface": surface, "mu": float(veh.tyre.mu)}


def export_controller_fmu(name: str, out: str | os.PathLike, params: dict | None = None, Ts: float = 0.05,
                          preset: str = "ddev-midsize", surface: str = "dry", force: bool = False) -> Path:
    """An FMU of the registered controller ``name`` with ``params`` as its parameters' start values
    (checked as ``make_controller`` checks them; every other parameter at its default).  An
    existing ``out`` is replaced only with ``force``."""
    from mmftc.control.registry import controller_params, entry, make_controller, resolve_params

    e = entry(name)
    values = resolve_params(name, dict(params or {}))
    cfg = _vehicle_config(preset, surface)
    check_fmu_out(out, force)           # before the controller is built (the slow part)
    # build it once here, so that a bad combination is reported now and not in the host tool
    make_controller(name, _vehicle(preset, surface), Ts, **values)
    ps = []
    for p in controller_params(name):
        v = values.get(p.name, p.default)
        if v is None:           # no FMI type holds "unset": the controller's own default applies
            continue
        kind = {float: "float", int: "int", bool: "bool", str: "str"}[p.kind]
        ps.append({"name": p.name, "kind": kind, "value": v, "help": p.help})
    cfg.update({"controller": name, "summary": e.summary, "Ts": float(Ts), "params": ps})
    return _build(out, "ControllerSlave", CONTROLLER_CLASS, cfg, force)


def export_plant_fmu(out: str | os.PathLike, preset: str = "ddev-midsize", surface: str = "dry",
                     initial_speed: float = 20.0, force: bool = False) -> Path:
    """An FMU of mmftc's 8DOF plant for the vehicle ``preset`` on ``surface`` (with its fault
    inputs, ``mmftc.interop.slaves``).  An existing ``out`` is replaced only with ``force``."""
    cfg = _vehicle_config(preset, surface)
    cfg["initial_speed"] = float(initial_speed)
    return _build(out, "PlantSlave", PLANT_CLASS, cfg, force)


def _vehicle(preset, surface):
    from mmftc.params import vehicle_preset
    return vehicle_preset(preset, surface)
