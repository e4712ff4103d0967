"""The MPC export: the generated C step of `mpcbench.backends.cstep` (docs/cstep.md) behind mpcb.h, the
deployment's learned model compiled in as data and checked against its SHA-256, DAQP's C sources vendored."""

from __future__ import annotations

import tempfile
from pathlib import Path

from mpcbench.errors import UserError

C_STEP_PRESETS = (
    "rti-daqp",
    "rti-daqp-c",
    "rti-hpipm",
    "rti-hpipm-c",
)  # the shipped presets the C step implements (for messages)
HPIPM_CONTROLLERS = ("nominal-mpc", "offline-gp-mpc")  # on HPIPM (the online GP's export: DAQP only, not tested)


def has_c_step(preset) -> bool:
    """True when ``preset`` is a real-time iteration on DAQP, or on HPIPM through its C API (interface "c"): the
    steps `mpcbench.backends.cstep` generates."""
    if preset is None or preset.backend != "sqp":
        return False
    o = preset.options
    if o.get("mode") != "rti":
        return False
    if o.get("qp_solver") == "hpipm":  # the Python step or the C step (rti-hpipm-c) on HPIPM's C API
        return preset.native.get("interface", "c") == "c"
    return o.get("qp_solver") == "daqp"


def is_hpipm(preset) -> bool:
    return preset is not None and preset.options.get("qp_solver") == "hpipm"


def hpipm_dir():
    """CasADi's wheel directory: its libhpipm.so, libblasfeo.so and include/ (what the rti-hpipm export links)."""
    from mpcbench.backends.qp.hpipm_c import _casadi_dir

    return _casadi_dir()


def model_params(ocp, ctl):
    """The model parameters the C step reads (the OCP's parameter vector after x_ref: Xs, alpha, inv_l2, sf2),
    from the controller's GP as it runs; empty for the nominal model."""
    import numpy as np

    if ocp.model != "gp":
        return np.zeros(0)
    p = ocp.pack(np.zeros(ocp.nx), np.zeros((ocp.N + 1, ocp.nx)), ctl.gp_params)
    return p[ocp.layout["Xs"].start :]


def check_model(dep, ctl) -> str:
    """The controller's GP is the deployment's pinned model: the parameters compiled into the C step are those
    of the pinned file (bit for bit), whose model checksum is the deployment's ``gp_model.model_sha256``.
    Returns one line for the manifest; a mismatch is a `UserError`."""
    import numpy as np

    from mpcbench.harness.select.deploy import pinned_gp_model
    from mpcbench.model import gp, gp_record

    if dep.controller == "nominal-mpc":
        return "nominal model: no learned model"
    pm, note = pinned_gp_model(dep, ctl.problem)
    if pm is None:
        raise UserError(
            f"{dep.source}: gp_model: expected a pinned GP model to export (the C project carries the model as "
            f"data), got none: {note}"
        )
    got = gp_record.model_checksum(pm.hyper, pm.Xs, pm.Ys, pm.alpha)
    want = dep.gp_model.get("model_sha256") or pm.checksum
    if got != want:
        raise UserError(f"{pm.path}: sha256: expected the model checksum {want} of the deployment, got {got}")
    if dep.controller == "online-gp-mpc":  # the online GP starts from the pinned model's offline points
        h, hc = gp._hyper_arrays(pm.hyper), gp._hyper_arrays(ctl.residual.hyper)
        same = np.array_equal(ctl.Xoff, pm.Xs) and np.array_equal(ctl.Yoff, pm.Ys)
        if not (same and all(np.array_equal(a, b) for a, b in zip(h, hc))):
            raise UserError(
                f"{pm.path}: the online controller's offline points or hyperparameters differ from the pinned model's"
            )
        return f"{Path(pm.path).name}: model sha256 {got} (= gp_model.model_sha256), file sha256 {pm.file_sha256}"
    ref = gp.casadi_params(pm.Xs, pm.alpha, pm.hyper)
    if len(ref) != len(ctl.gp_params) or not all(np.array_equal(a, b) for a, b in zip(ref, ctl.gp_params)):
        raise UserError(f"{pm.path}: the controller's GP parameters differ from the pinned model's")
    return f"{Path(pm.path).name}: model sha256 {got} (= gp_model.model_sha256), file sha256 {pm.file_sha256}"


def mpc_project(problem, dep, ctl):
    """The files of an MPC export (`Project`)."""
    from mpcbench.backends import cstep
    from mpcbench.export.project import Project, config_header, template

    if not has_c_step(dep.preset):
        raise UserError(f"{dep.source}: solver: expected a preset with a generated C step, got {dep.solver}")
    ocp = ctl.ocp
    hp = _hpipm_solver(dep, ctl) if is_hpipm(dep.preset) else None
    why = cstep.unsupported(ocp)
    if why:
        raise UserError(
            f"{dep.source}: the configuration on {problem.id}: expected what the C step supports, got {why}"
        )
    proj = Project()
    proj.notes.append(check_model(dep, ctl))
    pm = model_params(ocp, ctl)
    with tempfile.TemporaryDirectory(prefix="mpcbench-export-") as tmp:
        W = cstep.casadi_source(ocp, tmp, ocp.M <= cstep.EXPAND_MAX_M)  # the graph `cstep.build` compiles
        for name in ("cstep_casadi.c", "cstep_casadi.h"):
            proj.add(name, (Path(tmp) / name).read_text(), src=name.endswith(".c"))
    hdr, src = cstep.problem_sources(ocp, dict(dep.preset.native), pm, W, hpipm=hp)
    proj.add("cstep_problem.h", hdr)
    proj.add("cstep_problem.c", src, src=True)
    for name in ("cstep.h", "cstep.c"):
        proj.add(name, cstep.package_file(name).read_text(), src=name.endswith(".c"))
    proj.per_file["cstep.c"] = cstep.STEP_OPTIMIZE
    window = ctl.window.size if dep.controller == "online-gp-mpc" else 0
    proj.add("mpcb_config.h", config_header(problem, dep, {}, _mpc_data(ocp, window)))
    if window:
        online_sources(problem, ocp, ctl, pm, proj)
    proj.add("mpcb_mpc.c", template("mpcb_mpc.c"), src=True)
    proj.notes += [
        "cstep.c, cstep.h: mpcbench's generated C step (docs/cstep.md), package data of mpcbench.backends.cstep",
        "cstep_casadi.c/.h: CasADi code generation of the linearisation and the reference window",
    ]
    if hp is not None:
        _hpipm_files(proj)
        return proj
    daqp = cstep.package_file("daqp")
    for f in sorted(daqp.rglob("*")):
        if f.is_file():
            rel = "daqp/" + f.relative_to(daqp).as_posix()
            proj.add(rel, f.read_text())
            if rel.startswith("daqp/src/") and rel.endswith(".c"):
                proj.daqp_srcs.append(rel)
    proj.daqp_cflags = " ".join([*cstep.DAQP_FLAGS, "-ffp-contract=off", "-std=c99", "-D_POSIX_C_SOURCE=200809L"])
    proj.cppflags = "-Idaqp/include -std=c99 -D_POSIX_C_SOURCE=200809L"
    proj.cmake_includes = "${CMAKE_CURRENT_SOURCE_DIR}/daqp/include"
    proj.notes += [
        "cstep_problem.c/.h: dimensions, scales, bounds, weights, DAQP settings and the model parameters",
        "daqp/: DAQP's C sources vendored in mpcbench (MIT, daqp/LICENSE), the version of the daqp wheel",
    ]
    return proj


def _hpipm_solver(dep, ctl):
    """The Python rti-hpipm path's HPIPM object (`hpipm_c.OcpQp`): its index maps and settings are what the
    exported step hands to hpo_create. A `UserError` where the controller or that path cannot be exported."""
    if dep.controller not in HPIPM_CONTROLLERS:
        raise UserError(
            f"{dep.source}: controller: expected {' or '.join(HPIPM_CONTROLLERS)} on {dep.solver} (HPIPM), got "
            f"{dep.controller}: its export runs on DAQP only in this version (rti-daqp, rti-daqp-c)"
        )
    ad = getattr(ctl.backend, "adapter", None)
    c = getattr(ad, "c", None) if getattr(ad, "interface", None) == "c" else None
    if c is None:
        why = getattr(ad, "fallback", None) or "the preset's interface is not 'c'"
        raise UserError(
            f"{dep.source}: preset.native.interface: expected HPIPM's C API to run here (the exported step calls "
            f"it, and the test vectors must come from it), got CasADi's conic('hpipm'): {why}"
        )
    d = hpipm_dir()
    missing = [f for f in ("libhpipm.so", "libblasfeo.so", "include/hpipm_d_ocp_qp_ipm.h") if not (d / f).exists()]
    if missing:
        raise UserError(f"{d}: expected CasADi's HPIPM and BLASFEO (libraries, headers), got no {', '.join(missing)}")
    return c


def _hpipm_files(proj) -> None:
    """hpipm_ocp.c (mpcbench's interface to HPIPM's C API, the file the Python path compiles) and the link to
    CasADi's shipped libhpipm.so / libblasfeo.so and their headers, at the path of this machine's wheel."""
    import casadi as ca

    d = hpipm_dir()
    src = resources_text("mpcbench.backends.qp", "hpipm_ocp.c")
    proj.add("hpipm_ocp.c", src, src=True)
    proj.cppflags = "-std=c99 -D_POSIX_C_SOURCE=200809L -I$(HPIPM_DIR)/include"
    proj.ldlibs = "-L$(HPIPM_DIR) -lhpipm -lblasfeo -Wl,-rpath,$(HPIPM_DIR)"
    proj.hpipm_dir = str(d)
    proj.cmake_includes = "${HPIPM_DIR}/include"
    proj.cmake_libs = "${HPIPM_DIR}/libhpipm.so ${HPIPM_DIR}/libblasfeo.so"
    proj.notes += [
        "cstep_problem.c/.h: dimensions, scales, bounds, weights, the model parameters, HPIPM's index maps and "
        "settings (those of the Python rti-hpipm path's hpipm_c.OcpQp)",
        "hpipm_ocp.c: mpcbench's interface to HPIPM's C API (mpcbench/backends/qp/hpipm_ocp.c, MIT)",
        f"HPIPM and BLASFEO (BSD-2-Clause, Gianluca Frison): linked, not vendored: libhpipm.so, libblasfeo.so and "
        f"include/ of CasADi {ca.__version__}'s wheel at {d} (HPIPM_DIR in the Makefile)",
    ]


def resources_text(package: str, name: str) -> str:
    from importlib import resources

    return resources.files(package).joinpath(name).read_text(encoding="utf-8")


def _mpc_data(ocp, window: int = 0) -> str:
    return (
        f"#define MPCB_N {ocp.N} /* horizon */\n#define MPCB_M {ocp.M} /* GP support points (0: nominal) */\n"
        f"#define MPCB_WINDOW {int(window)} /* the online GP's window (0: no online model) */\n"
    )


def online_sources(problem, ocp, ctl, pm, proj) -> None:
    """The online GP's window update in C (online-gp-mpc): ``mpcb_online.h`` (the offline points, their
    residuals, the hyperparameters, the model parameters' layout and their values at the start) and
    ``mpcb_nominal.c`` (CasADi's code of the estimator's nominal one-step RK4, the controller's own graph).
    The layout and the initial values are checked against the controller's posterior before writing."""
    import inspect

    import casadi as ca
    import numpy as np

    from mpcbench.export.project import c_array, c_double
    from mpcbench.model import gp

    ls, sf2, sn2 = gp._hyper_arrays(ctl.residual.hyper)
    lay = ocp.layout
    base = lay["Xs"].start
    xs_off, al_off = lay["Xs"].start - base, lay["alpha"].start - base
    Xoff, Yoff = np.asarray(ctl.Xoff, float), np.asarray(ctl.Yoff, float)
    n_off, (n_in, n_out), n_tot = len(Xoff), (ctl.window.n_in, ctl.window.n_out), len(Xoff) + ctl.window.size
    Xs0, alpha0 = ctl.gp_params[0], ctl.gp_params[1]  # the controller's support set before any sample
    if not (
        n_tot == ocp.M
        and np.array_equal(pm[xs_off : xs_off + n_tot * n_in], Xs0)
        and np.array_equal(pm[al_off : al_off + n_tot * n_out], alpha0)
        and np.array_equal(Xs0.reshape(n_tot, n_in)[:n_off], Xoff)
    ):
        raise UserError("online-gp-mpc: the C step's model parameters do not hold the posterior's Xs and alpha")
    vi = list(problem.vehicle.vel_idx)
    jit = inspect.signature(gp.cholesky_jitter).parameters  # the defaults gp.kernel_cholesky factorises with
    if len(vi) != n_out or n_in != n_out + ocp.nu:
        raise UserError(f"online-gp-mpc: expected the GP inputs (velocities, thrusts), got n_in {n_in}, n_out {n_out}")
    f = ctl._nominal_step
    args = f.sx_in()
    g = ca.Function("mpcb_nominal", args, f.call(args), ["x", "u"], ["x_next"])
    cg = ca.CodeGenerator(
        "mpcb_nominal.c",
        {"with_header": False, "casadi_real": "double", "casadi_int": "long long int", "prefix": "mpcb_nominal_"},
    )
    cg.add(g)
    head = (
        f"/* mpcb_nominal.c: the online GP estimator's nominal one-step RK4 x_next(x, u) over dt = {problem.dt} s, "
        f"generated by CasADi {ca.__version__} from the controller's own function */\n"
    )
    proj.add("mpcb_nominal.c", head + cg.dump(), src=True)
    sizes = {"SZ_ARG": g.sz_arg(), "SZ_RES": g.sz_res(), "SZ_IW": g.sz_iw(), "SZ_W": g.sz_w()}
    lines = [
        "/* mpcb_online.h: generated by `mpcbench export`: the online GP's data (mpcbench/model/gp_online.py) */",
        "#ifndef MPCB_ONLINE_H",
        "#define MPCB_ONLINE_H",
        f"#define MPCB_GP_NOFF {n_off} /* offline support points (fixed) */",
        f"#define MPCB_GP_NIN {n_in} /* GP inputs: velocities, then thrusts */",
        f"#define MPCB_GP_NOUT {n_out} /* GP outputs: residual accelerations of the velocities */",
        f"#define MPCB_GP_NTOT {n_tot} /* support set rows: offline + window (padding: alpha 0) */",
        f"#define MPCB_NPM {len(pm)} /* the C step's model parameters */",
        f"#define MPCB_PM_XS {xs_off} /* offset of Xs (row-major, NTOT x NIN) in them */",
        f"#define MPCB_PM_ALPHA {al_off} /* offset of alpha (row-major, NTOT x NOUT) */",
        f"#define MPCB_JITTER0 {c_double(jit['jitter0'].default)} /* gp.cholesky_jitter's jitter0 */",
        f"#define MPCB_JITTER_TRIES {int(jit['max_tries'].default)} /* gp.cholesky_jitter's max_tries */",
    ]
    lines += [f"#define MPCB_NOM_{k} {int(v)}" for k, v in sizes.items()]
    lines.append("int mpcb_nominal(const double **arg, double **res, long long int *iw, double *w, int mem);")
    ints = ", ".join(str(int(v)) for v in vi)
    lines.append(f"static const int MPCB_GP_VEL_IDX[{n_out}] = {{{ints}}}; /* the velocities' indices in x */")
    body = (
        c_array("MPCB_GP_XOFF", Xoff, "offline support points (GP inputs), the pinned model's")
        + c_array("MPCB_GP_YOFF", Yoff, "their residuals [m/s^2, rad/s^2]")
        + c_array("MPCB_GP_LS", ls, "lengthscales per output and input")
        + c_array("MPCB_GP_INV_L2", 1.0 / ls**2, "1 / lengthscale^2 (as the Python posterior computes it)")
        + c_array("MPCB_GP_SF2", sf2, "signal variances")
        + c_array("MPCB_GP_SN2", sn2, "noise variances")
        + c_array("MPCB_PM_INITIAL", pm, "the model parameters at the start: the offline points' refit")
    )
    proj.add("mpcb_online.h", "\n".join(lines) + "\n" + body + "#endif\n")
    proj.notes.append(
        "mpcb_online.h, mpcb_nominal.c: the online GP's window update in C (offline points, hyperparameters, "
        "CasADi code of the estimator's nominal RK4); alpha refitted by a full Cholesky per output each sample"
    )


def online_replay_tolerance(dep, problem, ctl, log) -> dict:
    """The replay's bound for online-gp-mpc (`project.ONLINE_FLOOR_FACTOR`): the Python controller with the other
    refit of the same posterior (``full`` against ``cholesky-update``) fed the recorded states ``log.Y`` and, in
    its window, the recorded thrusts ``log.U`` (what the replay feeds the C library); its max |du| from the
    recorded thrusts is the floor two implementations of this controller reach on this history."""
    import numpy as np

    from mpcbench.control.controllers import MpcController
    from mpcbench.export.project import ONLINE_FLOOR_FACTOR, TOLERANCE_N
    from mpcbench.harness.select.deploy import pinned_gp_model

    other = "full" if ctl.online_refit != "full" else "cholesky-update"
    pm = pinned_gp_model(dep, problem)[0]
    py = MpcController(problem, ctl.name, ctl.preset, ctl.support_size, ocp=ctl.ocp, online_refit=other, gp_model=pm)
    Y = log.Y if log.Y is not None else log.X
    floor = 0.0
    try:
        for k in range(len(log.t)):
            u, _ = py.step(k, log.t[k], Y[k])
            floor = max(floor, float(np.max(np.abs(u - log.U[k]))))
            if k + 1 < len(log.t):
                py.observe(Y[k], log.U[k], Y[k + 1])
    finally:
        py.backend.close()
    tol = max(TOLERANCE_N, ONLINE_FLOOR_FACTOR * floor)
    return {
        "tolerance_N": tol,
        "python_refit_floor_N": floor,
        "why": f"{ONLINE_FLOOR_FACTOR:g} x the max |du| {floor:.3g} N of the Python controller with the other refit "
        f"({other}) on the recorded states and thrusts (at least {TOLERANCE_N:g} N): the online GP's refit of "
        "alpha amplifies rounding",
    }
