"""The whole RTI control step of ``rti-daqp`` as one generated C library, loaded through ``ctypes``.

`build` writes, for one `OCP` and a DAQP preset, the sources of docs/cstep.md into a temporary
directory: ``cstep_problem.h`` / ``cstep_problem.c`` (dimensions and constant arrays),
``cstep_casadi.c`` (CasADi's ``CodeGenerator``: ``cstep_lin`` is the same graph as the compiled
linearisation of `mpcbench.ocp.stages.HorizonLinearization`, ``cstep_ref`` the reference mapped
over the window), next to the package's static ``cstep.c``, ``cstep.h`` and DAQP 0.11's C sources
(``daqp/``). They are compiled into one shared library cached by the SHA-256 of every source and
the compiler command (`mpcbench.ocp.codegen`'s cache directory and compiler); a library already
there is loaded without compiling.

With an HPIPM preset (``rti-hpipm-c``) the step solves the sparse OCP-QP by HPIPM's C API
(``CSTEP_HPIPM``: mpcbench's ``hpipm_ocp.c`` compiled in, CasADi's ``libhpipm.so`` / ``libblasfeo.so``
linked) with the index maps and settings of the backend's own HPIPM adapter, in place of the condensing
and DAQP.

`CStep` holds the workspace (allocated once by ``cstep_create``) and calls ``cstep_step`` with
preallocated buffers: the controller (`mpcbench.control.controllers.MpcController`) calls it once
per step. Hard velocity bounds only (the soft form is refused at load: `unsupported`).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
import time
from importlib import resources
from pathlib import Path

import numpy as np

from mpcbench.backends.base import STATUSES  # the C step's status codes index it
from mpcbench.backends.qp.daqp import NAMES as daqp_names
from mpcbench.ocp.codegen import CompileInfo, _compiler_id, _interpreted, cache_dir, compiler
from mpcbench.ocp.nlp import OCP
from mpcbench.util.io import atomic_path

DAQP_NAMES = daqp_names  # DAQP's exit flags, defined once in `backends.qp.daqp`
DAQP_REAL = ("primal_tol", "dual_tol", "zero_tol", "pivot_tol", "progress_tol", "eps_prox", "eta_prox", "sing_tol")
DAQP_REAL += ("refactor_tol", "time_limit")
DAQP_INT = ("cycle_tol", "iter_limit")
OPTIMIZE = "-O2"  # the CasADi-generated code (the flag study: docs/cstep.md)
STEP_OPTIMIZE = "-O3"  # cstep.c (the condensing loops: 14.8 -> 9.4 us at N = 5 against -O2, docs/cstep.md)
# the right-hand side and its Jacobian as straight-line SX up to this M (the looped GP term above it): at
# M = 20 the linearisation took 100 us against 141 us looped (N = 5, docs/cstep.md); the straight-line code
# grows with M until it leaves the instruction cache (speed notes section 3: 53.6 us per evaluation at M = 80
# against 9.8 looped)
EXPAND_MAX_M = 40
DAQP_FLAGS = ("-O3", "-fassociative-math", "-fno-signed-zeros", "-fno-trapping-math")  # the daqp wheel's own
CFLAGS = ("-fPIC", "-std=c99", "-D_POSIX_C_SOURCE=200809L")


def daqp_archive(cc: str) -> tuple[Path | None, str | None]:
    """DAQP 0.11's C sources (package data ``daqp/``) compiled once with the wheel's own flags into a
    static archive in the compile cache (keyed by the sources, flags and compiler); ``(path, None)`` or
    ``(None, why)``."""
    src_dir = package_file("daqp")
    sources = sorted((src_dir / "src").glob("*.c"))
    hasher = hashlib.sha256()
    for p in sources + sorted((src_dir / "include").glob("*.h")):
        hasher.update(p.name.encode() + b"\0" + p.read_bytes() + b"\0")
    hasher.update(" ".join([*DAQP_FLAGS, *CFLAGS]).encode() + _compiler_id(cc).encode())
    root = cache_dir()
    out = root / f"daqp-0.11.0-{hasher.hexdigest()[:20]}.a"
    if out.is_file():
        return out, None
    ar = shutil.which("ar")
    if ar is None:
        return None, "no archiver (ar) on PATH for DAQP's static library"
    root.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="mpcbench-daqp-") as tmp:
        objs = []
        for i, src in enumerate(sources):
            obj = Path(tmp) / f"{i:02d}-{src.stem}.o"
            cmd = [cc, *DAQP_FLAGS, *CFLAGS, "-I", str(src_dir / "include"), "-c", str(src), "-o", str(obj)]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                return None, f"C compiler failed on DAQP's {src.name}: {proc.stderr.strip()[:300]}"
            objs.append(str(obj))
        tmp_a = Path(tmp) / out.name
        proc = subprocess.run([ar, "rcs", str(tmp_a), *objs], capture_output=True, text=True)
        if proc.returncode != 0:
            return None, f"ar failed: {proc.stderr.strip()[:300]}"
        with atomic_path(out) as staged:
            shutil.copyfile(tmp_a, staged)
    return out, None


def flags_record(optimize: str = OPTIMIZE, march: bool = False, qp: str = "daqp") -> dict:
    """The compiler flags of each piece of a build (recorded in the run's settings); ``qp``: ``daqp`` (its
    sources compiled here) or ``hpipm`` (mpcbench's ``hpipm_ocp.c`` compiled here, linked to CasADi's
    shipped ``libhpipm.so`` / ``libblasfeo.so``, built by CasADi)."""
    from mpcbench.backends.qp.hpipm_c import OPTIMIZE as HPO_OPTIMIZE

    arch = ["-march=native"] if march else []
    out = {
        "cstep.c": " ".join([STEP_OPTIMIZE, *arch, *CFLAGS]),
        "generated": " ".join([optimize, *arch, *CFLAGS]),
    }
    if qp == "hpipm":
        out["hpipm_ocp.c"] = " ".join([HPO_OPTIMIZE, *arch, *CFLAGS])
        out["hpipm"] = "CasADi's libhpipm.so / libblasfeo.so as shipped (not rebuilt)"
    else:
        out["daqp"] = " ".join([*DAQP_FLAGS, *CFLAGS])
    return out


class Info(ctypes.Structure):
    """``cstep_info`` of cstep.h."""

    _fields_ = [
        ("status", ctypes.c_int),
        ("qp_exitflag", ctypes.c_int),
        ("qp_iterations", ctypes.c_int),
        ("fallback", ctypes.c_int),
        ("prepared_at", ctypes.c_int),
        ("objective", ctypes.c_double),
        ("t_prepare", ctypes.c_double),
        ("t_linearize", ctypes.c_double),
        ("t_qp_build", ctypes.c_double),
        ("t_qp_solve", ctypes.c_double),
        ("t_feedback", ctypes.c_double),
        ("t_total", ctypes.c_double),
    ]


def native_status(status: int, flag: int, qp: str = "daqp") -> str:
    """The record's ``native_status``: the QP solver's exit name (DAQP's exit flag, HPIPM's return status), or
    the crossed bounds the solver never saw."""
    if qp == "hpipm":
        from mpcbench.backends.qp.hpipm import STATUS_NAMES

        if status == 4 and flag == 0:
            return "hpipm: lb > ub, not passed to the solver"
        return STATUS_NAMES.get(flag, str(flag))
    if status == 4 and flag == 0:
        return "daqp: lb > ub, not passed to the solver"
    return DAQP_NAMES.get(flag) or str(flag)


def unsupported(ocp: OCP) -> str | None:
    """Why the C step cannot run this OCP, or None."""
    if ocp.soft:
        return "soft velocity bounds (problem velocity_slack > 0): the C step has the hard-bounded QP only"
    return None


def package_file(name: str) -> Path:
    return Path(str(resources.files("mpcbench.backends.cstep").joinpath(name)))


def _c_array(ctype: str, name: str, values) -> str:
    vals = list(values)
    if not vals:
        vals = [0]
    if ctype == "double":
        body = ", ".join(_c_double(v) for v in vals)
    else:
        body = ", ".join(str(int(v)) for v in vals)
    return f"const {ctype} {name}[{len(vals)}] = {{{body}}};\n"


def _c_double(v: float) -> str:
    v = float(v)
    if np.isnan(v):
        return "NAN"
    if np.isinf(v):
        return "INFINITY" if v > 0 else "-INFINITY"
    return repr(v)  # shortest round-trip form: the same double


def problem_sources(ocp: OCP, native: dict, pm, W, hpipm=None) -> tuple[str, str]:
    """``cstep_problem.h`` and ``cstep_problem.c`` for ``ocp`` (hard bounds), DAQP settings ``native``,
    the built-in model parameters ``pm`` and the cost's weights ``W`` per entry of z (physical).

    ``hpipm`` (a `mpcbench.backends.qp.hpipm_c.OcpQp`, the Python rti-hpipm path's own): the step solves the
    sparse OCP-QP by HPIPM's C API instead of condensing for DAQP (``CSTEP_HPIPM``), ``hpo_create`` called
    with that object's index maps and settings (``cstep_hpo_*``), HPIPM's statuses mapped as
    `mpcbench.backends.qp.hpipm.STATUS` maps them."""
    from mpcbench.backends.qp.daqp import DEFAULTS

    N, nx, nu, nz = ocp.N, ocp.nx, ocp.nu, ocp.nz
    nX = (N + 1) * nx
    rows, cols = np.asarray(ocp.Jg_rows, int), np.asarray(ocp.Jg_cols, int)
    dyn = rows < nX
    r, c = rows[dyn], cols[dyn]
    k_row = r // nx
    is_x = c < nX
    D_sel, D_idx = np.flatnonzero(dyn)[is_x & (c == r)], r[is_x & (c == r)]
    fx = is_x & (c != r)
    if np.any(c[fx] // nx != k_row[fx] - 1):
        raise ValueError("cstep: a state entry of the Jacobian outside the stage blocks")
    Fx_sel = np.flatnonzero(dyn)[fx]
    Fx_idx = np.ravel_multi_index((k_row[fx] - 1, r[fx] % nx, c[fx] % nx), (N, nx, nx))
    fu = ~is_x & (c < ocp.nz_core)
    if np.any((c[fu] - nX) // nu != k_row[fu] - 1):
        raise ValueError("cstep: a thrust entry of the Jacobian outside the stage blocks")
    Fu_sel = np.flatnonzero(dyn)[fu]
    Fu_idx = np.ravel_multi_index((k_row[fu] - 1, r[fu] % nx, (c[fu] - nX) % nu), (N, nx, nu))
    b = np.asarray(ocp.bounded, int)
    bx, bu = b[b < nX], b[b >= nX] - nX
    Hd = np.asarray(ocp.H.diagonal(), float)
    settings = {**DEFAULTS, **native}
    lay = ocp.layout
    pm_off = lay["Xs"].start if ocp.model == "gp" else ocp.n_p
    defs = {
        "CSTEP_N": N,
        "CSTEP_NX": nx,
        "CSTEP_NU": nu,
        "CSTEP_NZ": nz,
        "CSTEP_NG": ocp.ng,
        "CSTEP_NP": ocp.n_p,
        "CSTEP_NPM": ocp.n_model_params,
        "CSTEP_PM_OFF": pm_off,
        "CSTEP_X0_OFF": lay["x0"].start,
        "CSTEP_XREF_OFF": lay["x_ref"].start,
        "CSTEP_NNZ": len(rows),
        "CSTEP_NB": len(b),
        "CSTEP_NBX": len(bx),
        "CSTEP_NBU": len(bu),
        "CSTEP_YAW": int(ocp.vehicle.yaw_idx),
        "CSTEP_ND": len(D_sel),
        "CSTEP_NFX": len(Fx_sel),
        "CSTEP_NFU": len(Fu_sel),
    }
    arrays = [
        ("double", "cstep_scale_z", ocp.scale_z),
        ("double", "cstep_lbz", ocp.lbz),
        ("double", "cstep_ubz", ocp.ubz),
        ("double", "cstep_W", W),
        ("double", "cstep_hx", Hd[:nX]),
        ("double", "cstep_hu", Hd[nX : ocp.nz_core]),
        ("int", "cstep_bounded", b),
        ("int", "cstep_bx", bx),
        ("int", "cstep_bu", bu),
        ("int", "cstep_shift_idx", ocp._shift_idx),
        ("int", "cstep_D_sel", D_sel),
        ("int", "cstep_D_idx", D_idx),
        ("int", "cstep_Fx_sel", Fx_sel),
        ("int", "cstep_Fx_idx", Fx_idx),
        ("int", "cstep_Fu_sel", Fu_sel),
        ("int", "cstep_Fu_idx", Fu_idx),
        ("double", "cstep_pm_default", np.asarray(pm, float).ravel()),
    ]
    if hpipm is None:
        arrays += [
            ("double", "cstep_daqp_real", [settings[k] for k in DAQP_REAL]),
            ("int", "cstep_daqp_int", [settings[k] for k in DAQP_INT]),
        ]
    else:
        _add_hpipm(hpipm, defs, arrays)
    h = [
        "/* generated by mpcbench.backends.cstep: the problem's dimensions and constants */",
        "#ifndef CSTEP_PROBLEM_H",
        "#define CSTEP_PROBLEM_H",
    ]
    h += [f"#define {k} {v}" for k, v in defs.items()]
    h.append(f"#define CSTEP_DT {_c_double(ocp.dt)}")
    h += [f"extern const {t} {n}[];" for t, n, _ in arrays]
    h.append("#endif")
    csrc = '/* generated by mpcbench.backends.cstep */\n#include <math.h>\n#include "cstep_problem.h"\n'
    csrc += "".join(_c_array(t, n, v) for t, n, v in arrays)
    return "\n".join(h) + "\n", csrc


def _add_hpipm(hpipm, defs: dict, arrays: list) -> None:
    """The ``CSTEP_HPIPM`` definitions and arrays of `problem_sources`: ``hpo_create``'s arguments, the index
    maps and settings of the Python rti-hpipm path's `OcpQp`, HPIPM's statuses as this project's."""
    from mpcbench.backends.qp.hpipm import STATUS as HPIPM_STATUS

    defs["CSTEP_HPIPM"] = 1
    defs.update({f"CSTEP_HPO_{k.upper()}": int(v) for k, v in hpipm.create_args.items()})
    defs["CSTEP_HPO_NSTATUS"] = len(HPIPM_STATUS)
    for k, v in hpipm.maps.items():
        arrays.append(("double" if k in ("h_val", "dopt") else "int", f"cstep_hpo_{k}", v))
    codes = [STATUSES.index(HPIPM_STATUS[c]) for c in range(len(HPIPM_STATUS))]
    arrays.append(("int", "cstep_hpipm_status", codes))


def casadi_source(ocp: OCP, directory: str, expand_rhs: bool = False):
    """``cstep_casadi.c`` / ``.h``: ``cstep_lin(z, p) -> (grad, g, Jg)`` and ``cstep_ref(t) -> x_ref``;
    returns the cost's weights per entry of z (`HorizonExpressions.W`)."""
    import casadi as ca

    from mpcbench.ocp.stages import HorizonExpressions, StageModel

    ex = HorizonExpressions(ocp, StageModel(ocp, expand_rhs=expand_rhs))
    lin = ca.Function("cstep_lin", [ex.z, ex.p], [ex.grad, ex.g_lin, ex.Jg], ["z", "p"], ["grad", "g", "Jg"])
    ts = ca.MX.sym("t", 1, ocp.N + 1)
    ref = ca.Function("cstep_ref", [ts], [ocp.problem.reference._mapped(ocp.N + 1)(ts)], ["t"], ["x_ref"])
    gen = ca.CodeGenerator("cstep_casadi.c", {"with_header": True})
    gen.add(lin)
    gen.add(ref)
    gen.generate(directory + os.sep)
    return ex.W


def build(ocp: OCP, native: dict, pm, optimize: str = OPTIMIZE, march: bool = False, expand_rhs=None, hpipm=None):
    """The compiled library's path and its `CompileInfo` (``(None, info)`` with the reason where nothing
    compiles). ``optimize``: the generated code's level (cstep.c: `STEP_OPTIMIZE`); ``march``: add
    ``-march=native`` to both (off by default: a deployment target differs); ``expand_rhs`` (None:
    ``M <= EXPAND_MAX_M``): the right-hand side as straight-line SX. ``hpipm``: the `hpipm_c.OcpQp` of the
    backend's HPIPM adapter (interface "c"): the step solves the sparse OCP-QP with HPIPM's C API
    (``CSTEP_HPIPM``, ``hpipm_ocp.c`` compiled in, CasADi's ``libhpipm.so`` / ``libblasfeo.so`` linked) in place
    of the condensing and DAQP."""
    import casadi as ca

    name = f"cstep-{ocp.problem.id}-{ocp.model}-N{ocp.N}-M{ocp.M}" + ("-hpipm" if hpipm is not None else "")
    cc, why = compiler()
    if cc is None:
        return None, _interpreted(name, why)
    if expand_rhs is None:
        expand_rhs = ocp.M <= EXPAND_MAX_M
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="mpcbench-cstep-") as tmp:
        d = Path(tmp)
        W = casadi_source(ocp, tmp, expand_rhs)
        hdr, src = problem_sources(ocp, native, pm, W, hpipm=hpipm)
        (d / "cstep_problem.h").write_text(hdr)
        (d / "cstep_problem.c").write_text(src)
        for f in ("cstep.c", "cstep.h"):
            shutil.copyfile(package_file(f), d / f)
        ours = [d / "cstep.c", d / "cstep_problem.c", d / "cstep_casadi.c"]
        native_arch = ["-march=native"] if march else []
        flags = {d / "cstep.c": [STEP_OPTIMIZE, *native_arch]}
        for p in ours[1:]:
            flags[p] = [optimize, *native_arch]
        if hpipm is not None:
            from mpcbench.backends.qp import hpipm_c

            hpo = d / "hpipm_ocp.c"
            hpo.write_bytes(resources.files("mpcbench.backends.qp").joinpath("hpipm_ocp.c").read_bytes())
            ours.append(hpo)
            flags[hpo] = [hpipm_c.OPTIMIZE, *native_arch]
            cdir = hpipm_c._casadi_dir()
        hasher = hashlib.sha256()
        for p in ours + [d / "cstep.h", d / "cstep_problem.h"]:
            hasher.update(p.name.encode() + b"\0" + p.read_bytes() + b"\0" + " ".join(flags.get(p, [])).encode())
        hasher.update(" ".join(CFLAGS).encode() + _compiler_id(cc).encode())
        hasher.update(ca.__version__.encode())
        if hpipm is None:
            archive, why = daqp_archive(cc)
            if archive is None:
                return None, _interpreted(name, why)
            hasher.update(archive.name.encode())
            inc_qp, link = ["-I", str(package_file("daqp") / "include")], [str(archive)]
        else:
            if not (cdir / "libhpipm.so").is_file() or not (cdir / "include" / "hpipm_d_ocp_qp_ipm.h").is_file():
                return None, _interpreted(name, f"CasADi's wheel at {cdir} has no libhpipm.so with its headers")
            hasher.update(str(cdir).encode())
            inc_qp = ["-I", str(cdir / "include")]
            link = ["-L", str(cdir), "-lhpipm", "-lblasfeo", f"-Wl,-rpath,{cdir}"]
        key = hasher.hexdigest()[:20]
        root = cache_dir()
        lib = root / f"{name}-{key}.so"
        source_bytes = sum(p.stat().st_size for p in ours)
        cache = "hit"
        if not lib.is_file():
            cache = "miss"
            root.mkdir(parents=True, exist_ok=True)
            inc = ["-I", str(d), *inc_qp]
            objs = []
            for p in ours:
                obj = p.with_suffix(".o")
                cmd = [cc, *flags[p], *CFLAGS, *inc, "-c", str(p), "-o", str(obj)]
                proc = subprocess.run(cmd, capture_output=True, text=True)
                if proc.returncode != 0:
                    return None, _interpreted(name, f"C compiler failed on {p.name}: {proc.stderr.strip()[:300]}")
                objs.append(str(obj))
            tmp_lib = d / lib.name
            cmd = [cc, "-shared", "-o", str(tmp_lib), *objs, *link, "-lm"]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                return None, _interpreted(name, f"linking failed: {proc.stderr.strip()[:300]}")
            with atomic_path(lib) as staged:
                shutil.copyfile(tmp_lib, staged)
    info = CompileInfo(
        True,
        cache,
        (time.perf_counter() - t0) if cache == "miss" else 0.0,
        None,
        str(lib),
        source_bytes,
        [
            "cstep_step",
            "cstep_lin",
            "cstep_ref",
            *(("daqp_update_ldp", "daqp_solve") if hpipm is None else ("hpo_solve",)),
        ],
    )
    return lib, info


class CStep:
    """The loaded C step of one `OCP`: ``step(t, x) -> (u, info)`` with every buffer preallocated."""

    def __init__(self, ocp: OCP, lib_path, pm=None, qp: str = "daqp"):
        self.ocp = ocp
        self.qp = qp  # the QP solver compiled in (daqp | hpipm): `native_status` names its exit codes
        self.lib = lib = ctypes.CDLL(str(lib_path))
        dbl_p = ctypes.POINTER(ctypes.c_double)
        lib.cstep_create.restype = ctypes.c_void_p
        lib.cstep_free.argtypes = [ctypes.c_void_p]
        lib.cstep_reset.argtypes = [ctypes.c_void_p]
        lib.cstep_set_model.argtypes = [ctypes.c_void_p, dbl_p, ctypes.c_int]
        lib.cstep_step.argtypes = [ctypes.c_void_p, ctypes.c_double, dbl_p, dbl_p]
        lib.cstep_step.restype = ctypes.c_int
        lib.cstep_last_info.argtypes = [ctypes.c_void_p]
        lib.cstep_last_info.restype = ctypes.POINTER(Info)
        lib.cstep_plan.argtypes = [ctypes.c_void_p]
        lib.cstep_plan.restype = dbl_p
        lib.cstep_plan_u.argtypes = [ctypes.c_void_p]
        lib.cstep_plan_u.restype = dbl_p
        lib.cstep_state_size.restype = ctypes.c_int
        lib.cstep_save_state.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        lib.cstep_restore_state.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        lib.cstep_shift_plan.argtypes = [ctypes.c_void_p, dbl_p, dbl_p]
        lib.cstep_shift_plan.restype = ctypes.c_int
        ws = lib.cstep_create()
        if not ws:
            raise MemoryError("cstep_create: out of memory")
        self.ws = ctypes.c_void_p(ws)
        self.x = np.zeros(ocp.nx)
        self.u = np.zeros(ocp.nu)
        self._xp, self._up = self.x.ctypes.data_as(dbl_p), self.u.ctypes.data_as(dbl_p)
        self.info = lib.cstep_last_info(self.ws).contents  # a view of the workspace's record
        # the record's ints and doubles as numpy views (two tolist() calls read it all: `record`)
        addr = ctypes.addressof(self.info)
        self._ints = np.ctypeslib.as_array((ctypes.c_int * 5).from_address(addr))
        off = Info.objective.offset
        self._dbls = np.ctypeslib.as_array((ctypes.c_double * 7).from_address(addr + off))
        self._step = lib.cstep_step
        self._state_size = lib.cstep_state_size()
        self.pm = np.zeros(ocp.n_model_params)
        if pm is not None:
            self.set_model(pm)

    def set_model(self, pm) -> None:
        """The model parameters (``n_model_params``, the OCP's layout after ``x_ref``)."""
        np.copyto(self.pm, np.asarray(pm, float).ravel())
        dbl_p = ctypes.POINTER(ctypes.c_double)
        if self.lib.cstep_set_model(self.ws, self.pm.ctypes.data_as(dbl_p), len(self.pm)) != 0:
            raise ValueError(f"cstep_set_model: expected {len(self.pm)} model parameters")

    def step(self, t: float, x) -> int:
        """One control step; the applied thrust is in ``self.u`` (overwritten next call), the record in
        ``self.info``; returns the status index."""
        self.x[:] = x
        return self._step(self.ws, t, self._xp, self._up)

    def record(self) -> tuple[list, list]:
        """The last step's record as two lists: ``[status, qp_exitflag, qp_iterations, fallback,
        prepared_at]`` and ``[objective, t_prepare, t_linearize, t_qp_build, t_qp_solve, t_feedback,
        t_total]`` (seconds)."""
        return self._ints.tolist(), self._dbls.tolist()

    def reset(self) -> None:
        self.lib.cstep_reset(self.ws)

    def plan(self):
        """``(z, U)`` copies of the current plan (scaled z, physical U (N, nu)), or ``(None, None)``."""
        pz, pu = self.lib.cstep_plan(self.ws), self.lib.cstep_plan_u(self.ws)
        if not pz:
            return None, None
        ocp = self.ocp
        return (
            np.ctypeslib.as_array(pz, (ocp.nz,)).copy(),
            np.ctypeslib.as_array(pu, (ocp.N * ocp.nu,)).reshape(ocp.N, ocp.nu).copy(),
        )

    def save_state(self) -> bytes:
        buf = ctypes.create_string_buffer(self._state_size)
        self.lib.cstep_save_state(self.ws, buf)
        return buf.raw

    def restore_state(self, state: bytes) -> None:
        self.lib.cstep_restore_state(self.ws, ctypes.create_string_buffer(state, self._state_size))

    def shift_plan(self, x):
        """The previous plan's next thrust (the plan shifted by one), None without a plan."""
        self.x[:] = x
        if not self.lib.cstep_shift_plan(self.ws, self._xp, self._up):
            return None
        return self.u.copy()

    def close(self) -> None:
        if self.ws:
            self.lib.cstep_free(self.ws)
            self.ws = ctypes.c_void_p(0)

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass
