"""acados peer worker: solves mpcbench's OCP with acados, driven over a pipe.

Run with the PEER venv's python (``mpcbench peers install acados`` builds it), never with
mpcbench's own: the acados wheel vendors casadi 3.6 and mpcbench needs casadi 3.8. This file
imports only the standard library, numpy, casadi and acados_template; it never imports the
``mpcbench`` package.

One model definition
--------------------
CasADi's serialisation does not cross the version boundary (a 3.8 ``Function.serialize()``
fails to load in 3.6: "Object written in version 9 but can only read version 1...6"). The
worker therefore runs mpcbench's *own model source* under the peer's casadi: it loads
``model/vehicle.py`` as a standalone module by file path (it imports only casadi and numpy)
and takes ``casadi_mean`` out of ``model/gp.py`` by its syntax tree (that function imports only
casadi; gp.py's scipy imports are not executed). The build message carries the plain data
(vehicle kind and parameters, GP sizes, weights, bounds, scales); the composition
``xdot = f_nominal + [0; gp_mean]`` mirrors ``mpcbench/ocp/nlp.py`` and is checked against it at
random points by tests/backends/test_acados_peer.py.

The acados OCP is posed in mpcbench's *scaled* variables (thrust / limit, body velocity /
limit, positions in m, yaw in rad), so bounds are +-1 and acados' residuals are measured in
the same scaled units as mpcbench's ``g``. Cost: acados' LINEAR_LS stage cost is
``dt * 1/2 |y - yref|_W^2``; ``W = 2 / dt * diag(Q sx^2, R su^2)`` and ``W_e = 2 diag(Qend sx^2)``
make it equal to mpcbench's ``J = sum_k Q e_k^2 + R u_k^2 + Qend e_N^2`` exactly.

Protocol
--------
Messages both ways are ``8-byte big-endian length + pickle`` (protocol 4) of a dict; arrays are
numpy float64. Requests ``{"cmd": ...}``:

- ``build``: ``{"desc": {...}, "cache_dir": str}`` -> ``{"ok", "hash", "dir", "reused", "build_s"}``
- ``solve``: ``{"x0", "x_ref" (N+1, nx), "pm" (or None: unchanged), "z" (scaled guess or None)}``
  -> ``{"ok", "status", "z", "sqp_iter", "qp_iter", "residuals", "cost", "t": {...}}``;
  ``t.user`` is the whole step as a Python user of acados pays it (set x0, references,
  parameters when changed, the initial guess; ``solve()``; get the trajectory), ``t.set``,
  ``t.solve`` (around ``solve()``), ``t.get``, and acados' own ``time_tot``, ``time_lin``,
  ``time_qp``, ``time_sim`` [s]; ``t.stats`` (statistics and residuals gathered after the step)
  and ``t.handler`` (the whole handling, message bytes in to reply ready) are outside it.
- ``predict``: ``{"X" (n, nx), "U" (n, nu), "pm"}`` -> one RK4 step by the worker's casadi
  model (``casadi``) and by acados' own ERK integrator (``acados``, an AcadosSimSolver of the
  same model) for each row.
- ``stats``: versions, hash, options handed to acados. ``ping``: ``{"ok": True}`` (the bare round trip).
- ``quit``.

An error reply is ``{"ok": False, "error": "..."}``. acados' C code prints to file
descriptor 1, so the protocol uses a duplicate of the original stdout and fd 1 is pointed at
stderr.
"""

from __future__ import annotations

import ast
import hashlib
import importlib.util
import json
import os
import pickle
import struct
import sys
import time
import traceback

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # the builder beside this file (run as a script)
from acados_worker_build import PeerBuilder  # noqa: E402

PROTOCOL_VERSION = 1


# ---- pipe ---------------------------------------------------------------------------------------
def read_msg(f):
    """The next message and the perf_counter time its bytes had arrived (None at end of input)."""
    head = f.read(8)
    if len(head) < 8:
        return None, 0.0
    (n,) = struct.unpack(">Q", head)
    data = f.read(n)
    return pickle.loads(data), time.perf_counter()


def write_msg(f, obj):
    data = pickle.dumps(obj, protocol=4)
    f.write(struct.pack(">Q", len(data)) + data)
    f.flush()


# ---- environment ------------------------------------------------------------------------------------
def acados_env():
    """Point acados_template at the wheel: sys.path, ACADOS_SOURCE_DIR, ACADOS_PYTHON_INTERFACE_PATH."""
    import acados  # the wheel's package: paths only

    template = acados.TEMPLATE_DIR
    os.environ["ACADOS_SOURCE_DIR"] = acados.DIR
    os.environ["ACADOS_PYTHON_INTERFACE_PATH"] = template
    os.environ.setdefault("TERA_PATH", acados.TERA_PATH)
    parent = os.path.dirname(template)
    if parent not in sys.path:
        sys.path.insert(0, parent)
    # the wheel's libraries carry no rpath: load them (global symbols) before acados_template does,
    # so the dynamic loader finds them by soname
    import ctypes
    import glob

    for pattern in ("libblasfeo.so*", "libhpipm.so*", "libqpOASES_e.so*", "libacados.so*"):
        for lib in sorted(glob.glob(os.path.join(acados.LIB_DIR, pattern)))[-1:]:
            ctypes.CDLL(lib, mode=ctypes.RTLD_GLOBAL)
    return acados.DIR


def load_model_code(src: str):
    """mpcbench's vehicle module and ``casadi_mean`` from its source folder, under this casadi."""
    vpath = os.path.join(src, "model", "vehicle.py")
    name = "_mpcbench_peer_vehicle"
    spec = importlib.util.spec_from_file_location(name, vpath)
    vmod = importlib.util.module_from_spec(spec)
    sys.modules[name] = vmod  # dataclasses look their module up
    spec.loader.exec_module(vmod)
    gpath = os.path.join(src, "model", "gp.py")
    with open(gpath, encoding="utf-8") as fh:
        gsrc = fh.read()
    tree = ast.parse(gsrc, gpath)
    node = next((n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "casadi_mean"), None)
    if node is None:
        raise RuntimeError(f"{gpath}: no top-level function casadi_mean")
    ns: dict = {}
    exec(compile(ast.Module(body=[node], type_ignores=[]), gpath, "exec"), ns)  # noqa: S102 (our own source)
    with open(vpath, "rb") as fh:
        vbytes = fh.read()
    code_hash = hashlib.sha256(vbytes + ast.unparse(node).encode()).hexdigest()
    return vmod, ns["casadi_mean"], code_hash


def model_expr(desc: dict, vmod, casadi_mean):
    """(x, u, pm, xdot) in physical units, exactly as mpcbench/ocp/nlp.py composes it."""
    import casadi as ca

    veh = vmod.Vehicle(desc["vehicle_kind"], vmod.VehicleParams(**desc["vehicle_params"]))
    nx, nu = veh.nx, veh.nu
    x, u = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
    pm = ca.SX.sym("pm", desc["n_model_params"])
    if desc["model"] == "nominal":
        xdot = veh.f_nominal(x, u)
    elif desc["model"] == "oracle":
        xdot = veh.f_oracle(x, u)
    else:
        n_in, n_out, M = desc["n_in"], desc["n_out"], desc["M"]
        mean = casadi_mean(n_in, n_out, M)
        sizes = [M * n_in, M * n_out, n_out * n_in, n_out]
        parts, off = [], 0
        for s in sizes:
            parts.append(pm[off : off + s])
            off += s
        mu = mean(ca.vertcat(x[veh.vel_idx], u), *parts)
        xdot = veh.f_nominal(x, u) + ca.vertcat(ca.SX.zeros(veh.npos + 1), mu)
    return veh, x, u, pm, xdot


def _scalar(v) -> float:
    """acados' getters return 1-element arrays."""
    import numpy as np

    return float(np.asarray(v).ravel()[0])


# ---- the solver -------------------------------------------------------------------------------------
class Peer(PeerBuilder):
    def __init__(self):
        self.solver = None
        self.sim = None
        self.desc = None

    # build --------------------------------------------------------------------------------------
    def build(self, desc: dict, cache_dir: str) -> dict:
        import casadi as ca
        import numpy as np

        t0 = time.perf_counter()
        install = acados_env()

        vmod, casadi_mean, code_hash = load_model_code(desc["mpcbench_src"])
        # not in the hash: the interface (both load the same generated solver; Cython adds a module) and
        # warm_start_first_qp (a run-time option, set below)
        key = json.dumps(
            {k: v for k, v in desc.items() if k not in ("mpcbench_src", "interface", "warm_start_first_qp")},
            sort_keys=True,
        )
        self.interface = desc.get("interface", "ctypes")
        if self.interface not in ("ctypes", "cython"):
            raise ValueError(f"interface: expected 'ctypes' or 'cython', got {self.interface!r}")
        versions = self.versions()
        digest = hashlib.sha256(
            (key + code_hash + json.dumps(versions, sort_keys=True) + str(PROTOCOL_VERSION)).encode()
        ).hexdigest()[:20]
        self.hash, self.desc, self.vmod = digest, desc, vmod
        veh, x, u, pm, xdot = model_expr(desc, vmod, casadi_mean)
        self.nx, self.nu, self.N = veh.nx, veh.nu, desc["N"]
        sx, su = np.asarray(desc["scale_x"], float), np.asarray(desc["scale_u"], float)
        self.sx, self.su = sx, su
        f_phys = ca.Function("f_phys", [x, u, pm], [xdot])
        self.f_phys, self.rk4 = f_phys, vmod.rk4
        model, dynamics = self._model(desc, f_phys, vmod, pm, digest)
        ocp = self._ocp(model, desc, dynamics)
        reused = self._load_solver(ocp, cache_dir, digest, versions, install)
        if desc.get("warm_start_first_qp"):
            # acados warm-starts a QP (qp_solver_warm_start) only from an SQP call's second QP on unless
            # this is set; an RTI call solves one QP, so without it qp_solver_warm_start has no effect
            self.solver.options_set("warm_start_first_qp", 1)
        self.options["warm_start_first_qp"] = bool(desc.get("warm_start_first_qp"))
        self.pm_set = None
        return {
            "ok": True,
            "hash": digest,
            "dir": self.out_dir,
            "reused": reused,
            "build_s": time.perf_counter() - t0,
            "options": self.options,
            "interface": self.interface,
            "solver_class": type(self.solver).__name__,
        }

    # solve --------------------------------------------------------------------------------------
    def solve(self, msg: dict) -> dict:
        import numpy as np

        s, nx, nu, N = self.solver, self.nx, self.nu, self.N
        sx = self.sx
        t0 = time.perf_counter()
        x0 = np.asarray(msg["x0"], float) / sx
        s.set(0, "lbx", x0)
        s.set(0, "ubx", x0)
        xr = np.asarray(msg["x_ref"], float).reshape(N + 1, nx) / sx
        yref = np.zeros(nx + nu)
        for k in range(N):
            yref[:nx] = xr[k]
            s.set(k, "yref", yref)
        s.set(N, "yref", xr[N])
        pm = msg.get("pm")
        if pm is not None and len(pm):  # offline GP: once at set-up; online GP: every step it changes
            pm = np.asarray(pm, float)
            for k in range(N + 1):
                s.set(k, "p", pm)
            self.pm_set = pm
        z = msg.get("z")
        if z is not None:
            z = np.asarray(z, float)
            nX = (N + 1) * nx
            for k in range(N + 1):
                s.set(k, "x", z[k * nx : (k + 1) * nx])
            for k in range(N):
                s.set(k, "u", z[nX + k * nu : nX + (k + 1) * nu])
        t1 = time.perf_counter()
        status = s.solve()
        t2 = time.perf_counter()
        zout = np.empty((N + 1) * nx + N * nu)
        for k in range(N + 1):
            zout[k * nx : (k + 1) * nx] = s.get(k, "x")
        nX = (N + 1) * nx
        for k in range(N):
            zout[nX + k * nu : nX + (k + 1) * nu] = s.get(k, "u")
        t3 = time.perf_counter()
        # after the timed step: acados' own statistics and residuals (recomputed for RTI)
        t = {"set": t1 - t0, "solve": t2 - t1, "get": t3 - t2, "user": t3 - t0}
        for f in ("time_tot", "time_lin", "time_qp", "time_sim"):
            t[f] = _scalar(s.get_stats(f))
        sqp_iter = int(_scalar(s.get_stats("sqp_iter")))
        try:
            qp_iter = int(np.sum(s.get_stats("qp_iter")))
        except Exception:  # noqa: BLE001 - older interfaces
            qp_iter = -1
        try:
            res = [float(r) for r in s.get_residuals(recompute=True)]
        except Exception:  # noqa: BLE001
            res = [float("nan")] * 4
        t["stats"] = time.perf_counter() - t3  # outside the user's step: statistics and residuals
        return {
            "ok": True,
            "status": int(status),
            "z": zout,
            "sqp_iter": sqp_iter,
            "qp_iter": qp_iter,
            "residuals": dict(zip(("stat", "eq", "ineq", "comp"), res)),
            "cost": _scalar(s.get_cost()),
            "t": t,
        }

    # one-step prediction ----------------------------------------------------------------------------
    def predict(self, msg: dict) -> dict:
        import numpy as np

        X, U = np.atleast_2d(msg["X"]), np.atleast_2d(msg["U"])
        pm = np.asarray(msg.get("pm", np.zeros(0)), float)
        dt, sub = self.desc["dt"], self.desc["substeps"]
        f = lambda xx, uu: self.f_phys(xx, uu, pm)  # noqa: E731
        cas = np.array([np.asarray(self.rk4(f, X[i], U[i], dt, sub)).ravel() for i in range(len(X))])
        sim = self._sim_solver()
        aca = np.empty_like(cas)
        for i in range(len(X)):
            sim.set("x", X[i] / self.sx)
            sim.set("u", U[i] / self.su)
            if pm.size:
                sim.set("p", pm)
            st = sim.solve()
            if st != 0:
                raise RuntimeError(f"AcadosSimSolver status {st}")
            aca[i] = np.asarray(sim.get("x")).ravel() * self.sx
        return {"ok": True, "casadi": cas, "acados": aca}

    @staticmethod
    def versions() -> dict:
        import casadi
        import numpy
        from importlib import metadata

        try:
            wheel = metadata.version("comma-deps-acados")
        except metadata.PackageNotFoundError:
            wheel = "unknown"
        return {
            "comma-deps-acados": wheel,
            "casadi": casadi.__version__,
            "numpy": numpy.__version__,
            "python": sys.version.split()[0],
        }

    def stats(self) -> dict:
        return {
            "ok": True,
            "versions": self.versions(),
            "hash": getattr(self, "hash", None),
            "options": getattr(self, "options", None),
            "protocol": PROTOCOL_VERSION,
        }


def main() -> int:
    proto_out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # C-level prints (code generation, compiler, acados) go to stderr
    sys.stdout = sys.stderr
    proto_in = sys.stdin.buffer
    peer = Peer()
    while True:
        msg, t_in = read_msg(proto_in)
        if msg is None or msg.get("cmd") == "quit":
            if msg is not None:
                write_msg(proto_out, {"ok": True})
            return 0
        try:
            cmd = msg.get("cmd")
            if cmd == "build":
                reply = peer.build(msg["desc"], msg["cache_dir"])
            elif cmd == "solve":
                reply = peer.solve(msg)
            elif cmd == "predict":
                reply = peer.predict(msg)
            elif cmd == "stats":
                reply = peer.stats()
            elif cmd == "ping":  # the bare round trip (benchmarks time the pipe with it)
                reply = {"ok": True}
            else:
                reply = {"ok": False, "error": f"unknown command {cmd!r}"}
        except Exception as exc:  # noqa: BLE001 - every failure goes back over the pipe
            traceback.print_exc(file=sys.stderr)
            reply = {"ok": False, "error": f"{type(exc).__name__}: {exc}"[:2000]}
        if "t" in reply:  # the worker's whole handling of the message, bytes in to reply ready
            reply["t"]["handler"] = time.perf_counter() - t_in
        write_msg(proto_out, reply)


if __name__ == "__main__":
    raise SystemExit(main())
