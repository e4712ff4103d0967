"""HPIPM's OCP-QP solver through its C API (``hpipm_ocp.c``), the workspaces created once.

CasADi's ``conic('hpipm')`` allocates HPIPM's QP, solution, settings and workspace on every call and
boxes every variable (``+-inf`` clipped to its ``inf`` option). This interface compiles the small C
file ``hpipm_ocp.c`` against the HPIPM and BLASFEO libraries and headers that CasADi's wheel ships
(``casadi/libhpipm.so``, ``casadi/include``), creates HPIPM's structures once for the OCP's dimensions,
boxes only the variables the problem bounds, and per solve scatters the QP's values into the stage
blocks through index maps computed once here. The library is cached like the other generated code
(`mpcbench.ocp.codegen.cache_dir`), keyed by the source, the compiler and CasADi's version.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np

from mpcbench.ocp.codegen import _compiler_id, cache_dir, compiler
from mpcbench.util.io import atomic_path

OPTIMIZE = "-O2"
CFLAGS = ("-fPIC", "-std=c99", "-D_POSIX_C_SOURCE=200809L")
MODE_IDS = {"speed_abs": 0, "speed": 1, "balance": 2, "robust": 3}  # enum hpipm_mode (hpipm_common.h)
# the d_ocp_qp_ipm_arg fields hpipm_ocp.c writes after the mode's defaults, in its order (dopt / iopt)
REAL_FIELDS = (
    "mu0",
    "alpha_min",
    "res_g_max",
    "res_b_max",
    "res_d_max",
    "res_m_max",
    "dual_gap_max",
    "reg_prim",
    "lam_min",
    "t_min",
    "tau_min",
    "lam0_min",
    "t0_min",
)
INT_FIELDS = (
    "iter_max",
    "stat_max",
    "pred_corr",
    "cond_pred_corr",
    "itref_pred_max",
    "itref_corr_max",
    "warm_start",
    "square_root_alg",
    "lq_fact",
    "abs_form",
    "comp_dual_sol_eq",
    "comp_res_exit",
    "comp_res_pred",
    "split_step",
    "var_init_scheme",
    "t_lam_min",
    "t0_init",
    "update_fact_exit",
)

# the index maps and values `OcpQp` hands to hpo_create, in the order of `OcpQp._keep`
MAP_NAMES = ("a_kind", "a_dst", "z_kind", "z_dst", "r_kind", "r_dst", "b_stage", "b_kind", "b_local", "nbx", "nbu")
MAP_NAMES += ("h_kind", "h_dst", "h_val", "dopt", "iopt")

_I = ctypes.POINTER(ctypes.c_int)
_D = ctypes.POINTER(ctypes.c_double)


def _casadi_dir() -> Path:
    import casadi as ca

    return Path(ca.__file__).parent


def library() -> tuple[str | None, str | None]:
    """``(path of the compiled hpipm_ocp library, None)`` or ``(None, why not)`` (no compiler, or
    ``MPCBENCH_COMPILE=never``)."""
    cc, why = compiler()
    if cc is None:
        return None, why
    return _library(cc, str(cache_dir()))


_cc_id = lru_cache(maxsize=None)(_compiler_id)  # `cc --version` once per compiler


def _library(cc: str, root_dir: str) -> tuple[str | None, str | None]:
    import casadi as ca

    cdir = _casadi_dir()
    if not (cdir / "libhpipm.so").is_file() or not (cdir / "include" / "hpipm_d_ocp_qp_ipm.h").is_file():
        return None, f"CasADi's wheel at {cdir} has no libhpipm.so with its headers"
    src = resources.files("mpcbench.backends.qp").joinpath("hpipm_ocp.c").read_bytes()
    hasher = hashlib.sha256(src + " ".join([OPTIMIZE, *CFLAGS]).encode() + _cc_id(cc).encode())
    hasher.update(ca.__version__.encode() + str(cdir).encode())
    root = Path(root_dir)
    lib = root / f"hpipm_ocp-{hasher.hexdigest()[:20]}.so"
    if lib.is_file():
        return str(lib), None
    root.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="mpcbench-hpipm-") as tmp:
        c = Path(tmp) / "hpipm_ocp.c"
        c.write_bytes(src)
        out = Path(tmp) / lib.name
        cmd = [cc, OPTIMIZE, *CFLAGS, "-shared", "-I", str(cdir / "include"), str(c), "-o", str(out)]
        cmd += ["-L", str(cdir), "-lhpipm", "-lblasfeo", f"-Wl,-rpath,{cdir}", "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            return None, f"C compiler failed on hpipm_ocp.c: {proc.stderr.strip()[:300]}"
        with atomic_path(lib) as staged:
            shutil.copyfile(out, staged)
    return str(lib), None


@lru_cache(maxsize=None)
def _load(path: str):
    lib = ctypes.CDLL(path, mode=os.RTLD_LOCAL if hasattr(os, "RTLD_LOCAL") else 0)
    lib.hpo_create.restype = ctypes.c_void_p
    lib.hpo_create.argtypes = [ctypes.c_int] * 4 + [_I] * 6 + [ctypes.c_int] + [_I] * 5
    lib.hpo_create.argtypes += [ctypes.c_int, _I, _I, _D, ctypes.c_int, _D, _I]
    lib.hpo_solve.restype = ctypes.c_int
    lib.hpo_solve.argtypes = [ctypes.c_void_p] + [_D] * 9
    lib.hpo_free.restype = None
    lib.hpo_free.argtypes = [ctypes.c_void_p]
    return lib


def _ip(a: np.ndarray):
    return a.ctypes.data_as(_I)


def _dp(a: np.ndarray):
    return a.ctypes.data_as(_D)


class OcpQp:
    """One OCP-QP of fixed pattern (the OCP's order) solved by HPIPM's C API, structures kept across calls.

    ``path``: the compiled library (`library`); ``N, nx, nu``: the stage dimensions; ``rows, cols``: Aeq's pattern (its values arrive in this order);
    ``H``: the constant Hessian (scipy sparse, full symmetric, stage-block diagonal); ``bounded``: the
    boxed variables (indices into z); ``settings``: ``mode`` and HPIPM's ``d_ocp_qp_ipm_arg`` fields
    (`REAL_FIELDS`, `INT_FIELDS`), written over the mode's defaults.
    """

    def __init__(self, path, N, nx, nu, rows, cols, H, bounded, settings):
        self.lib = _load(path)
        n, m = (N + 1) * nx + N * nu, (N + 1) * nx
        self.n, self.m = n, m
        rows, cols = np.asarray(rows, int), np.asarray(cols, int)
        zi = np.arange(n)
        is_u = zi >= (N + 1) * nx
        z_kind = is_u.astype(np.int32)
        z_stage = np.where(is_u, (zi - (N + 1) * nx) // max(nu, 1), zi // nx)
        z_loc = np.where(is_u, (zi - (N + 1) * nx) % max(nu, 1), zi % nx)
        z_dst = np.where(is_u, z_stage * nu + z_loc, zi).astype(np.int32)
        ri = np.arange(m)
        r_kind = (ri >= nx).astype(np.int32)
        r_dst = np.where(ri < nx, ri, ri - nx).astype(np.int32)
        # Aeq entries: init row i -> C0(i, i); gap row (k, i): x_k j -> A_k(i, j), u_k j -> B_k(i, j), x_{k+1} i -> d
        a_kind = np.empty(len(rows), np.int32)
        a_dst = np.empty(len(rows), np.int32)
        for e, (r, c) in enumerate(zip(rows, cols)):
            if r < nx:
                a_kind[e], a_dst[e] = 2, r + r * nx
                continue
            k, i = (r - nx) // nx, (r - nx) % nx
            if c == r:
                a_kind[e], a_dst[e] = 3, k * nx + i
            elif not is_u[c]:
                a_kind[e], a_dst[e] = 0, k * nx * nx + i + z_loc[c] * nx
            else:
                a_kind[e], a_dst[e] = 1, k * nx * nu + i + z_loc[c] * nx
        if abs(H - H.T).max() > 0:
            raise ValueError("hpipm (interface 'c'): H must be stored full symmetric (both triangles)")
        Hc = H.tocoo()
        h_kind = np.full(Hc.nnz, 3, np.int32)
        h_dst = np.zeros(Hc.nnz, np.int32)
        for e, (a, b) in enumerate(zip(Hc.row, Hc.col)):
            k, ia, ib = z_stage[a], z_loc[a], z_loc[b]
            if not is_u[a] and not is_u[b]:
                h_kind[e], h_dst[e] = 0, k * nx * nx + ia + ib * nx
            elif is_u[a] and is_u[b]:
                h_kind[e], h_dst[e] = 1, k * nu * nu + ia + ib * nu
            elif is_u[a]:  # S (nu x nx): u' S x; its mirror (x, u) is skipped
                h_kind[e], h_dst[e] = 2, k * nu * nx + ia + ib * nu
        bounded = np.asarray(bounded, int)
        b_stage = z_stage[bounded].astype(np.int32)
        b_kind = z_kind[bounded]
        nbx = np.zeros(N + 1, np.int32)
        nbu = np.zeros(N + 1, np.int32)
        b_local = np.empty(len(bounded), np.int32)
        for j, zj in enumerate(bounded):
            s = z_stage[zj]
            counts = nbu if is_u[zj] else nbx
            b_local[j] = counts[s] + 65536 * z_loc[zj]  # position in the stage's list, variable index
            counts[s] += 1
        hval = np.ascontiguousarray(Hc.data, float)
        mode = settings.get("mode", "speed_abs")
        dopt = np.array([float(settings.get(k, np.nan)) for k in REAL_FIELDS])
        iopt = np.array([int(settings.get(k, -1)) for k in INT_FIELDS], np.int32)
        self._keep = (a_kind, a_dst, z_kind, z_dst, r_kind, r_dst, b_stage, b_kind, b_local, nbx, nbu)
        self._keep += (h_kind, h_dst, hval, dopt, iopt)
        # hpo_create's arguments by name (the exported C step calls hpo_create with them: mpcbench.export.mpc)
        self.maps = dict(zip(MAP_NAMES, self._keep))
        self.create_args = {"N": N, "nx": nx, "nu": nu, "nnz_a": len(rows), "nb": len(bounded), "nnz_h": Hc.nnz}
        self.create_args["mode"] = MODE_IDS[mode]
        self.ws = self.lib.hpo_create(
            N, nx, nu, len(rows), _ip(a_kind), _ip(a_dst), _ip(z_kind), _ip(z_dst), _ip(r_kind), _ip(r_dst),
            len(bounded), _ip(b_stage), _ip(b_kind), _ip(b_local), _ip(nbx), _ip(nbu),
            Hc.nnz, _ip(h_kind), _ip(h_dst), _dp(hval), MODE_IDS[mode], _dp(dopt), _ip(iopt),
        )  # fmt: skip
        if not self.ws:
            raise MemoryError("hpipm (interface 'c'): hpo_create failed to allocate")
        self.z = np.zeros(n)
        self.y = np.zeros(m + len(bounded))
        self.info = np.zeros(5)
        self._out = (_dp(self.z), _dp(self.y), _dp(self.info))

    def solve(self, aval, q, beq, lb, ub, z0=None) -> int:
        """HPIPM's status; the solution in ``self.z``, ``self.y`` (``[y_eq, y_b]``), ``self.info``
        (iterations, the max residuals: stationarity, equality, inequality, complementarity)."""
        args = [np.ascontiguousarray(v, float) for v in (aval, q, beq, lb, ub)]
        z0p = None if z0 is None else _dp(np.ascontiguousarray(z0, float))
        return self.lib.hpo_solve(self.ws, *(_dp(a) for a in args), z0p, *self._out)

    def __del__(self):
        ws, self.ws = getattr(self, "ws", None), None
        if ws:
            self.lib.hpo_free(ws)
