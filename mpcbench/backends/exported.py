"""Presets of an exported C controller: ``backend = "exported"``, ``[options] project = "DIR"``.

A project written by ``mpcbench export`` (docs/export.md) is a whole controller (x_k in, u_k out), not an
OCP solver: `mpcbench.control.controllers.make_controller` builds an
`mpcbench.control.exported.ExportedController` for such a preset, and the harness runs it in a bench cell
like any preset (docs/export.md, "The exported library in the benchmark"). This module validates the preset
when it is loaded (the project directory, its manifest ``export.json``), says whether it can run here (its
``libmpcb.so`` built) and gives the records a run keeps (the library, the manifest's checksum).

``project`` is a path to the project directory, relative to the preset file's directory or absolute.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from mpcbench.backends.base import Backend, SolverPreset
from mpcbench.backends.options import Option, problems

MANIFEST = "export.json"  # the project's manifest (written by `mpcbench export`)
LIBRARY = "libmpcb.so"  # `make shared` in the project: what ctypes loads
FORMAT = "mpcbench-export-1"
# what a bench cell needs from the manifest (exports of this round write them; an older export: export again)
MANIFEST_KEYS = ("controller", "problem", "support_size", "gp_seed", "overrides", "horizon", "preset")
PREFIX = "exported-"  # an exported controller's preset name starts with it (the reports find them by it)


def project_dir(preset: SolverPreset) -> Path:
    """The preset's project directory: ``options.project``, relative to the preset file's directory."""
    p = Path(str(preset.options.get("project", "")))
    src = Path(preset.source) if preset.source and not preset.source.startswith("<") else None
    if not p.is_absolute() and src is not None:
        p = src.parent / p
    return p.resolve()


def read_manifest(project: Path) -> tuple[dict | None, tuple[str, str, object] | None]:
    """(the manifest of an exported project, None) or (None, (key, expected, got)) for the preset's error."""
    key = "options.project"
    want = f"an exported project directory (with {MANIFEST}, written by `mpcbench export`)"
    if not project.is_dir():
        return None, (key, want, f"{project} (not a directory)")
    try:
        man = json.loads((project / MANIFEST).read_text(encoding="utf-8"))
    except OSError:
        return None, (key, want, f"{project} (no {MANIFEST})")
    except ValueError as exc:
        return None, (key, want, f"{project / MANIFEST} (not JSON: {exc})")
    if not isinstance(man, dict) or man.get("format") != FORMAT:
        return None, (key, f"a manifest of format {FORMAT!r}", f"{project / MANIFEST}")
    missing = [k for k in MANIFEST_KEYS if k not in man]
    if missing:
        return None, (
            key,
            f"an export whose {MANIFEST} records {', '.join(MANIFEST_KEYS)} (export it again with this mpcbench)",
            f"{project / MANIFEST} without {', '.join(missing)}",
        )
    return man, None


def manifest_sha256(preset: SolverPreset) -> str | None:
    """SHA-256 of the project's ``export.json`` (it holds the SHA-256 of every file of the project), or None."""
    try:
        return hashlib.sha256((project_dir(preset) / MANIFEST).read_bytes()).hexdigest()
    except OSError:
        return None


class Exported(Backend):
    """The records of an exported controller's preset; it runs whole steps (`ExportedController`), never an
    OCP solve."""

    name = "exported"
    OPTIONS = {"project": Option("str")}

    @classmethod
    def requires(cls, preset):
        return ()

    @classmethod
    def available(cls, preset):
        lib = project_dir(preset) / LIBRARY
        if not lib.is_file():
            return False, f"{lib} is not built (make -C {lib.parent} shared)"
        return True, None

    @classmethod
    def native_schema(cls, preset):
        return {}  # an exported controller takes no solver settings: they are compiled in

    @classmethod
    def preset_problems(cls, preset):
        found = problems("options", preset.options, cls.OPTIONS) or problems("native", preset.native, {})
        if found:
            return found
        if not preset.name.startswith(PREFIX):
            return [("name", f"a name starting with {PREFIX!r} (an exported controller's preset)", preset.name)]
        if "project" not in preset.options:
            return [("options.project", "the exported project's directory (a string)", "nothing (missing)")]
        _, bad = read_manifest(project_dir(preset))
        return [bad] if bad else []

    def solve(self, p, guess):
        raise TypeError(
            f"preset {self.preset.name!r}: an exported controller runs whole control steps "
            "(mpcbench.control.exported.ExportedController), not OCP solves"
        )

    def settings(self) -> dict:
        d = project_dir(self.preset)
        return {"backend": self.name, "project": str(d), "export_sha256": manifest_sha256(self.preset)}

    def compile_info(self) -> dict:
        return {
            "compiled": True,
            "cache": None,
            "compile_s": 0.0,
            "reason": None,
            "library": str(project_dir(self.preset) / LIBRARY),
        }
