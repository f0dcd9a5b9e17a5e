"""The paper's figures for our plant (matplotlib, Agg backend, PNG).

* :func:`tracking_error_figure` - roll, pitch and heave tracking errors of every controller
  (Figs. 5-8 and 10a);
* :func:`tracking_figure` - desired and actual posture of one controller (Fig. 10b);
* :func:`parameter_figure` - the online estimates theta_hat without (ARC) and with (ARCPI)
  initialisation (Fig. 9).
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

AXIS_LABELS = (("roll", "rad", 1.0), ("pitch", "rad", 1.0), ("heave", "mm", 1e3))
COLOURS = {"PID": "tab:gray", "SMC": "tab:orange", "ARC": "tab:blue", "ARCPI": "tab:green",
           "SMC-integral": "tab:red", "SMC-paper-model": "tab:brown", "ARC-paper-model": "tab:purple",
           "ARCPI-paper-model": "tab:olive"}


def _title(result) -> str:
    return f"{result.scenario.name}, {result.load} ({result.load_kg:g} kg), seed {result.seed}"


def tracking_error_figure(result, path: Path, controllers=None) -> Path:
    names = [n for n in (controllers or result.controllers) if result.controllers[n].record is not None]
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for name in names:
        rec = result.controllers[name].record
        err = rec.error
        for i, (axis, unit, scale) in enumerate(AXIS_LABELS):
            axes[i].plot(rec.time, err[:, i] * scale, lw=0.7, color=COLOURS.get(name),
                         label=f"{name} (rms {result.controllers[name].errors[axis]['e_rms'] * scale:.3g} {unit})")
    for i, (axis, unit, _) in enumerate(AXIS_LABELS):
        axes[i].set_ylabel(f"{axis} error ({unit})")
        axes[i].grid(True, alpha=0.3)
        axes[i].legend(fontsize=7, loc="upper right")
        end = result.controllers[names[0]].record.time[-1] if names else 0.0
        axes[i].axvspan(end - 10.0, end, color="0.9", zorder=-1)
    axes[-1].set_xlabel("time (s); shaded: the last 10 s of Eq. (52)")
    fig.suptitle(f"Tracking errors - {_title(result)}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def tracking_figure(result, path: Path, controller: str = "ARCPI") -> Path:
    if controller not in result.controllers or result.controllers[controller].record is None:
        controller = next(n for n in result.controllers if result.controllers[n].record is not None)
    rec = result.controllers[controller].record
    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for i, (axis, unit, scale) in enumerate(AXIS_LABELS):
        axes[i].plot(rec.time, rec.posture_desired[:, i] * scale, "k--", lw=0.8, label="desired")
        axes[i].plot(rec.time, rec.posture[:, i] * scale, color=COLOURS.get(controller), lw=0.8,
                     label=controller)
        axes[i].set_ylabel(f"{axis} ({unit})")
        axes[i].grid(True, alpha=0.3)
        axes[i].legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(f"Posture tracking ({controller}) - {_title(result)}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def parameter_figure(result, path: Path) -> Path | None:
    names = [n for n in ("ARC", "ARCPI") if n in result.controllers
             and result.controllers[n].record is not None
             and result.controllers[n].record.theta is not None]
    if not names:
        return None
    labels = ("b (N s/m)", "A_f (N)", "theta_3 (N)")
    fig, axes = plt.subplots(3, len(names), figsize=(5 * len(names), 7), sharex=True, squeeze=False)
    for col, name in enumerate(names):
        rec = result.controllers[name].record
        for row in range(3):
            for leg in range(3):
                axes[row, col].plot(rec.time, rec.theta[:, leg, row], lw=0.8, label=f"leg {leg + 1}")
            axes[row, col].set_ylabel(labels[row])
            axes[row, col].grid(True, alpha=0.3)
        axes[0, col].set_title(f"{name}: {'without' if name == 'ARC' else 'with'} initialisation")
        axes[0, col].legend(fontsize=7)
        axes[-1, col].set_xlabel("time (s)")
    fig.suptitle(f"Estimated parameters (Fig. 9) - {_title(result)}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_figures(result, out_dir: Path) -> list[Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = f"{result.scenario.name}_{result.load}"
    paths = [tracking_error_figure(result, out_dir / f"{stem}_errors.png"),
             tracking_figure(result, out_dir / f"{stem}_tracking.png")]
    theta = parameter_figure(result, out_dir / f"{stem}_parameters.png")
    if theta is not None:
        paths.append(theta)
    return paths
