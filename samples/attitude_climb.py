"""Fly over the top and back with :class:`rectify.attitude.Simulator`; write a CSV and a plot.

The body starts level on a heading of 30° with a bank of 10° (``--bank``). A pitch torque
of 1.5 about the body y axis for 6 s (the pitch damper holds the rate near 0.5 rad/s)
carries the nose up and over the top, passing beside the zenith by about the bank angle,
to a pitch of about 166°; the reverse torque for 6 s and 3 s of coasting bring it back to
level. No controller acts, only the rate dampers.

Since the body turns about its y axis only, the B sequence (yaw ψ, roll Φ, pitch θ)
describes the flight almost by its pitch θ_B alone (ψ_B and Φ_B stay constant while B is
integrated, and drift slightly with the first-order integration in A). In the A sequence
(yaw ψ, pitch θ, roll φ) the nose passes close to A's gimbal lock: θ_A turns back at
about 90° minus the bank, while ψ_A and φ_A swing through half a turn near the top. The
integration runs in B there (``|sin θ_A| ≥ 0.7``), and the A angles, derived through
``Atan3``, stay continuous. With ``--bank 0`` the nose goes straight through the vertical
and θ_A runs on past 90°.

Writes ``attitude_climb.csv`` (time, sequence, both angle sets in degrees, body rates)
and, when matplotlib is installed (``pip install "rectify[plot]"``), the plot
``attitude_climb.png``, into the folder given on the command line (default: the current
folder)::

    python samples/attitude_climb.py out/
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

from rectify import rotation
from rectify.attitude import Simulator

COLUMNS = [
    "time_s",
    "mode",
    "psi_a_deg",
    "theta_a_deg",
    "phi_a_deg",
    "psi_b_deg",
    "Phi_b_deg",
    "theta_b_deg",
    "wx_rad_s",
    "wy_rad_s",
    "wz_rad_s",
]
ANGLE_FIELDS = ["psi_a", "theta_a", "phi_a", "psi_b", "Phi_b", "theta_b"]


def fly(bank_deg: float) -> np.ndarray:
    """The flight: +1.5 pitch torque for 60 steps, -1.5 for 60, none for 30 (dt = 0.1 s)."""
    sim = Simulator(angles_a=np.radians([30.0, 0.0, bank_deg]))
    up, down, coast = [(0.0, 1.5, 0.0)] * 60, [(0.0, -1.5, 0.0)] * 60, [(0.0, 0.0, 0.0)] * 30
    torque = np.array(up + down + coast)
    return sim.run(len(torque), torque=torque)


def write_csv(history: np.ndarray, path: Path) -> None:
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(COLUMNS)
        for rec in history:
            angles = [f"{np.degrees(rec[name]):.10f}" for name in ANGLE_FIELDS]
            rates = [f"{rec[name]:.12f}" for name in ("wx", "wy", "wz")]
            writer.writerow([f"{rec['t']:.4f}", rec["mode"], *angles, *rates])


def plot(history: np.ndarray, path: Path) -> bool:
    """Plot both angle sets and the rates; False if matplotlib is not installed."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return False
    t = history["t"]
    in_b = history["mode"] == "B"
    fig, axes = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    panels = [
        ("A sequence: A41 = X(φ) Y(θ) Z(ψ)", ["psi_a", "theta_a", "phi_a"], ["ψ", "θ", "φ"]),
        ("B sequence: B41 = Y(θ) X(Φ) Z(ψ)", ["psi_b", "Phi_b", "theta_b"], ["ψ", "Φ", "θ"]),
    ]
    for ax, (title, fields, labels) in zip(axes, panels):
        for field, label in zip(fields, labels):
            ax.plot(t, np.degrees(history[field]), label=label)
        ax.set_title(title)
        ax.set_ylabel("degrees")
    for name in ("wx", "wy", "wz"):
        axes[2].plot(t, history[name], label=name)
    axes[2].set_title("body rates")
    axes[2].set_ylabel("rad/s")
    axes[2].set_xlabel("time (s)")
    for ax in axes:
        ax.fill_between(
            t, 0, 1, where=in_b, step="post", color="0.85", transform=ax.get_xaxis_transform()
        )
        ax.grid(True, alpha=0.4)
        ax.legend(loc="upper right")
    axes[0].text(0.01, 0.92, "shaded: integrated in B", transform=axes[0].transAxes)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", nargs="?", default=".", help="output folder (default: .)")
    parser.add_argument(
        "--bank", type=float, default=10.0, help="initial bank angle in degrees (default: 10)"
    )
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    history = fly(args.bank)
    A41 = rotation.aircraft_a(history["psi_a"], history["theta_a"], history["phi_a"])
    B41 = rotation.aircraft_b(history["psi_b"], history["Phi_b"], history["theta_b"])
    switches = int(np.count_nonzero(history["mode"][1:] != history["mode"][:-1]))
    print(
        f"{len(history) - 1} steps, {switches} switches between A and B, "
        f"max |A41 - B41| = {np.abs(A41 - B41).max():.2e}, "
        f"peak θ_B = {np.degrees(history['theta_b'].max()):.1f}°, "
        f"peak θ_A = {np.degrees(history['theta_a'].max()):.1f}°"
    )
    csv_path = out / "attitude_climb.csv"
    write_csv(history, csv_path)
    print(f"wrote {csv_path}")
    png_path = out / "attitude_climb.png"
    if plot(history, png_path):
        print(f"wrote {png_path}")
    else:
        print(
            'matplotlib is not installed: no plot written (pip install "rectify[plot]" '
            "or pip install matplotlib)",
            file=sys.stderr,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
