"""The learned model as a recorded artefact: what a run records of its GP, and the pinned model a
deployment carries (one format, ``mpcbench-gp-model/1``, JSON).

A model record (`model_record`) is plain JSON data::

    format          "mpcbench-gp-model/1"
    input_names     GP inputs, e.g. ["u", "v", "w", "r", "F1", ..., "F6"]
    output_names    GP outputs, e.g. ["du/dt", "dv/dt", "dw/dt", "dr/dt"] (residual accelerations)
    outputs         one table per output: lengthscales {input: l} (input units), sf2, sn2 (output
                    units^2), lml (log marginal likelihood on the training samples, nats), restart_lml
                    (every start's final LML, null: failed), chosen_start, at_bound ["l[2]=upper", ...]
    warnings        the fit's warnings (sf2/sn2 at a bound, tied starts with different hyperparameters)
    support         {"X": (M, n_in), "Y": (M, n_out), "selection": {...}}: the support set the OCP uses
                    (online GP-MPC: its offline points; the window is added in closed loop)
    alpha           (M, n_out) posterior weights on the support set
    fit             {"restarts", "cache" (hit | miss | off | pinned | refit), "fit_s", "n_samples",
                     "data_sha256" (the training samples' identity), "seed"}
    training        {"X": (n, n_in), "Y": (n, n_out)}: the offline training samples (canonical order)
    sha256          `model_checksum`: SHA-256 of the canonical JSON of (lengthscales, sf2, sn2,
                    support X, support Y, alpha), floats by their shortest round-trip repr

The checksum names the exact bytes of the model used; the same hyperparameters on two machines can
still differ in alpha's last bits (BLAS), which is why a deployment pins the model's file and checks
the file's own SHA-256 (`load_pinned`) instead of recomputing anything.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mpcbench.errors import UserError
from mpcbench.model import gp

FORMAT = "mpcbench-gp-model/1"


def _list(a) -> list:
    return np.asarray(a, dtype=float).tolist()


def model_checksum(hyper: gp.GpHyper, Xs, Ys, alpha) -> str:
    """SHA-256 of the model's defining numbers (module docstring)."""
    doc = {
        "lengthscales": _list(hyper.lengthscales),
        "sf2": _list(hyper.sf2),
        "sn2": _list(hyper.sn2),
        "Xs": _list(Xs),
        "Ys": _list(Ys),
        "alpha": _list(alpha),
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def hyper_doc(hyper: gp.GpHyper) -> dict:
    """The hyperparameters as compact JSON data (the store's ``gp_hyper`` column)."""
    return {"lengthscales": _list(hyper.lengthscales), "sf2": _list(hyper.sf2), "sn2": _list(hyper.sn2)}


def model_record(
    rm, Xs, Ys, alpha, *, input_names, output_names, selection=None, seed=None, training: bool = True
) -> dict:
    """The record of a residual model ``rm`` (`residual.ResidualModel`) with support (Xs, Ys) and alpha."""
    hyper, rep = rm.hyper, rm.report
    ls = np.asarray(hyper.lengthscales, dtype=float)
    rl = rep.restart_lml
    outputs = []
    for j, name in enumerate(output_names):
        outputs.append(
            {
                "name": name,
                "lengthscales": {n: float(ls[j, i]) for i, n in enumerate(input_names)},
                "sf2": float(hyper.sf2[j]),
                "sn2": float(hyper.sn2[j]),
                "lml": float(rep.lml[j]),
                "restart_lml": [] if rl is None else [float(v) if np.isfinite(v) else None for v in rl[j]],
                "chosen_start": rep.chosen[j] if j < len(rep.chosen) else None,
                "at_bound": list(rep.at_bound[j]) if j < len(rep.at_bound) else [],
            }
        )
    rec = {
        "format": FORMAT,
        "input_names": list(input_names),
        "output_names": list(output_names),
        "outputs": outputs,
        "warnings": list(rep.warnings),
        "support": {"X": _list(Xs), "Y": _list(Ys), "selection": selection or {}},
        "alpha": _list(alpha),
        "fit": {
            "restarts": int(rep.restarts),
            "cache": rm.cache,
            "fit_s": float(rm.fit_seconds),
            "n_samples": int(rm.X.shape[0]),
            "data_sha256": rm.data_sha256,
            "seed": seed,
        },
        "sha256": model_checksum(hyper, Xs, Ys, alpha),
    }
    if training:
        rec["training"] = {"X": _list(rm.X), "Y": _list(rm.Y)}
    return rec


def summary(rec: dict) -> dict:
    """What a store row keeps of a model record (the ``gp_*`` run columns)."""
    hyper = {
        "lengthscales": [[o["lengthscales"][n] for n in rec["input_names"]] for o in rec["outputs"]],
        "sf2": [o["sf2"] for o in rec["outputs"]],
        "sn2": [o["sn2"] for o in rec["outputs"]],
    }
    return {
        "gp_model_sha256": rec["sha256"],
        "gp_data_sha256": rec["fit"].get("data_sha256"),
        "gp_hyper": json.dumps(hyper, sort_keys=True, separators=(",", ":")),
        "gp_lml": float(sum(o["lml"] for o in rec["outputs"])),
        "gp_fit_warnings": "; ".join(rec.get("warnings", [])),
        "gp_fit_cache": rec["fit"].get("cache"),
    }


# ----------------------------------------------------------------------------- pinned model
@dataclass(frozen=True)
class PinnedModel:
    """A model read from a deployment's sidecar file, its bytes checked against the pinned SHA-256."""

    path: str
    file_sha256: str
    record: dict
    hyper: gp.GpHyper
    Xs: np.ndarray
    Ys: np.ndarray
    alpha: np.ndarray
    X: np.ndarray  # training samples
    Y: np.ndarray

    @property
    def checksum(self) -> str:
        return self.record["sha256"]


def pinned_record(pm: PinnedModel) -> dict:
    """What a run on a pinned model records: the file's record, its ``fit`` saying where it came from."""
    return {
        **pm.record,
        "fit": {
            **pm.record.get("fit", {}),
            "cache": "pinned",
            "pinned_file": pm.path,
            "pinned_file_sha256": pm.file_sha256,
        },
    }


def file_sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def write_model_file(path: Path, rec: dict) -> str:
    """Write a model record as the sidecar file (atomically); returns the file's SHA-256."""
    from mpcbench.util.io import write_text

    text = json.dumps(rec, sort_keys=True, indent=1) + "\n"
    write_text(path, text)
    return file_sha256(text.encode("utf-8"))


def _arr(src, key, value, shape_desc, ndim=2):
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise UserError(f"{src}: {key}: expected {shape_desc} of numbers, got {str(value)[:60]}") from None
    if a.ndim != ndim or not np.all(np.isfinite(a)):
        raise UserError(f"{src}: {key}: expected {shape_desc} of finite numbers, got shape {a.shape}")
    return a


def load_pinned(path, sha256: str, *, n_in: int | None = None, n_out: int | None = None) -> PinnedModel:
    """Read the sidecar model file, refuse it unless its bytes have SHA-256 ``sha256``, validate it.
    Every mistake is a one-line `UserError` naming the file and the key."""
    src = str(path)
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise UserError(f"{src}: (file): expected the pinned GP model file, got {exc.strerror or exc}") from None
    got = file_sha256(data)
    if got != str(sha256).lower():
        raise UserError(
            f"{src}: sha256: expected {sha256} (gp_model.sha256 of the deployment), got {got}: "
            "the pinned GP model file was changed or replaced"
        )
    try:
        rec = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise UserError(f"{src}: (syntax): expected JSON, got {exc}") from None
    if not isinstance(rec, dict) or rec.get("format") != FORMAT:
        raise UserError(
            f"{src}: format: expected {FORMAT!r}, got {rec.get('format') if isinstance(rec, dict) else rec!r}"
        )
    for key in ("input_names", "output_names", "outputs", "support", "alpha", "training", "sha256"):
        if key not in rec:
            raise UserError(f"{src}: {key}: expected a value, got nothing (missing)")
    ins, outs = rec["input_names"], rec["output_names"]
    if not isinstance(ins, list) or not all(isinstance(n, str) for n in ins) or len(set(ins)) != len(ins):
        raise UserError(f"{src}: input_names: expected a list of distinct names, got {ins!r:.60}")
    if not isinstance(outs, list) or not isinstance(rec["outputs"], list) or len(rec["outputs"]) != len(outs):
        raise UserError(f"{src}: outputs: expected one table per output name ({len(outs)}), got {rec['outputs']!r:.60}")
    if n_in is not None and len(ins) != n_in:
        raise UserError(f"{src}: input_names: expected {n_in} GP inputs for this vehicle, got {len(ins)}")
    if n_out is not None and len(outs) != n_out:
        raise UserError(f"{src}: output_names: expected {n_out} GP outputs for this vehicle, got {len(outs)}")
    ls, sf2, sn2 = [], [], []
    for j, o in enumerate(rec["outputs"]):
        lsj = o.get("lengthscales") if isinstance(o, dict) else None
        if not isinstance(lsj, dict) or sorted(lsj) != sorted(ins):
            raise UserError(
                f"{src}: outputs[{j}].lengthscales: expected a table with the keys {', '.join(ins)}, got {lsj!r:.60}"
            )
        vals = [lsj[n] for n in ins] + [o.get("sf2"), o.get("sn2")]
        if (
            any(isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0 for v in vals)
            or min(vals[:-1]) <= 0
        ):
            raise UserError(f"{src}: outputs[{j}]: expected positive finite lengthscales and sf2, sn2 >= 0, got {vals}")
        ls.append(vals[:-2])
        sf2.append(vals[-2])
        sn2.append(vals[-1])
    hyper = gp.GpHyper(np.array(ls, dtype=float), np.array(sf2, dtype=float), np.array(sn2, dtype=float))
    sup = rec["support"] if isinstance(rec["support"], dict) else {}
    Xs = _arr(src, "support.X", sup.get("X"), "an M x n_in array")
    Ys = _arr(src, "support.Y", sup.get("Y"), "an M x n_out array")
    alpha = _arr(src, "alpha", rec["alpha"], "an M x n_out array")
    tr = rec["training"] if isinstance(rec["training"], dict) else {}
    X = _arr(src, "training.X", tr.get("X"), "an n x n_in array")
    Y = _arr(src, "training.Y", tr.get("Y"), "an n x n_out array")
    M = Xs.shape[0]
    for key, a, shape in (
        ("support.X", Xs, (M, len(ins))),
        ("support.Y", Ys, (M, len(outs))),
        ("alpha", alpha, (M, len(outs))),
        ("training.X", X, (X.shape[0], len(ins))),
        ("training.Y", Y, (X.shape[0], len(outs))),
    ):
        if a.shape != shape:
            raise UserError(f"{src}: {key}: expected shape {shape}, got {a.shape}")
    if model_checksum(hyper, Xs, Ys, alpha) != rec["sha256"]:
        raise UserError(
            f"{src}: sha256: expected the checksum of the model's numbers, got {rec['sha256']!r} "
            "(the record does not match its own numbers)"
        )
    return PinnedModel(src, got, rec, hyper, Xs, Ys, alpha, X, Y)
