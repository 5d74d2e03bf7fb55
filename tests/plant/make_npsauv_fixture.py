"""Regenerate tests/plant/data/npsauv_xdot.json: the real MSS `npsauv.m` evaluated by GNU Octave.

    python tests/plant/make_npsauv_fixture.py --mss PATH/TO/MSS [--commit 736a3d1...]

PATH/TO/MSS is a git clone of github.com/cybergalactic/MSS (a bare mirror will do): the files are
read with `git show COMMIT:PATH`, so the fixture records exactly which npsauv.m it came from. Needs
`octave-cli` (Debian: apt-get install octave). For every case (a state x, the commands ui, and a
current Vc, βc) the fixture holds npsauv.m's ẋ, and the ẋ of a copy with the cross-flow drag
switched off (its one line `Cdy = 0.5;    Cdz = 0.6;` made zeros, nothing else changed), so that the
test can check the cross-flow separately from the rest; and npsauv.m's mass matrix M.

The cases are drawn from a fixed seed within npsauv.m's actuator limits (±20°, 1500 rpm, so its
saturation never bites), at depths of 2 m and more (where the plant's surface model does not act),
and with |η| = |0.012 n/u| below 2.9 (beyond it, with n and u of opposite signs, npsauv.m takes the
square root of a negative number). Some have w = 0, where npsauv.m's pitch cross-flow moment and
the plant's agree (see plant/crossflow.py); one backs up with the propeller astern (u < 0), where
the plant's propulsion term deliberately differs from npsauv.m's; and some have a current, level
(φ = θ = 0: npsauv.m turns the current into body axes by ψ alone) and with the propeller stopped
(npsauv.m's propulsion term uses u over ground, the plant's u through the water).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import tempfile
from pathlib import Path

import numpy as np

MSS_COMMIT = "736a3d128ccd5ecb3736eba231bbf046de7bdafa"
FILES = ("CRAFT/AUV/models/npsauv.m", "LIBRARY/kinematics/eulerang.m", "LIBRARY/kinematics/Rzyx.m",
         "LIBRARY/kinematics/Tzyx.m", "LIBRARY/modeling/gvect.m", "LIBRARY/kinematics/Smtrx.m", "GNC/sat.m")
CROSS_FLOW_LINE = "Cdy = 0.5;    Cdz = 0.6;"
OUT = Path(__file__).parent / "data" / "npsauv_xdot.json"

DRIVER = r"""
c = dlmread('cases.txt');
out = zeros(rows(c), 34);
for i = 1:rows(c)
  x = c(i, 1:17)'; ui = c(i, 18:22)'; Vc = c(i, 23); betaVc = c(i, 24);
  out(i, 1:17) = npsauv(x, ui, Vc, betaVc)';
  out(i, 18:34) = npsauv_nocf(x, ui, Vc, betaVc)';
end
[~, ~, M] = npsauv();
fid = fopen('out.txt', 'w'); fprintf(fid, [repmat('%.17g ', 1, 34) '\n'], out'); fclose(fid);
fid = fopen('M.txt', 'w'); fprintf(fid, [repmat('%.17g ', 1, 6) '\n'], M'); fclose(fid);
"""


def cases(seed: int = 24) -> list[tuple[list[float], list[float], float, float]]:
    rng = np.random.default_rng(seed)
    lim = math.radians(20.0)
    out = []

    def add(x, ui, vc=0.0, beta=0.0):
        out.append(([float(t) for t in x], [float(t) for t in ui], float(vc), float(beta)))

    # straight and level at 1.8 m/s at the trim shaft speed (n = u/0.012 rad/s), and at rest
    n_trim = 1.8 / 0.012 * 60 / (2 * math.pi)
    add([1.8, 0, 0, 0, 0, 0, 0, 0, 10, 0, 0, 0, 0, 0, 0, 0, n_trim], [0, 0, 0, 0, n_trim])
    add([0] * 8 + [20] + [0] * 8, [0] * 5)
    for k in range(40):
        u = rng.uniform(0.5, 2.5)
        v, w = rng.uniform(-0.3, 0.3, 2)
        if k % 4 == 0:
            w = 0.0
        p, q, r = rng.uniform(-0.1, 0.1, 3)
        phi, theta = rng.uniform(-0.3, 0.3, 2)
        psi = rng.uniform(-math.pi, math.pi)
        pos = [rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(2.0, 80.0)]
        act = list(rng.uniform(-0.9 * lim, 0.9 * lim, 4))
        n = rng.uniform(300.0, 1450.0)
        cmd = list(rng.uniform(-0.9 * lim, 0.9 * lim, 4)) + [rng.uniform(300.0, 1450.0)]
        add([u, v, w, p, q, r, *pos, phi, theta, psi, *act, n], cmd)
    # astern: u < 0 with the propeller astern (η > 0), and a propeller astern while moving ahead slowly
    add([-0.6, 0.05, 0.02, 0.01, -0.02, 0.03, 0, 0, 15, 0.05, -0.1, 1.0, 0.1, -0.1, 0.05, 0.05, -300.0],
        [0.1, -0.1, 0.05, 0.05, -300.0])
    add([1.2, -0.05, 0.04, -0.01, 0.02, -0.03, 0, 0, 15, -0.05, 0.1, -1.0, -0.1, 0.1, 0.0, 0.0, -500.0],
        [-0.1, 0.1, 0.0, 0.0, -500.0])
    # currents, propeller stopped, level (npsauv.m turns the current into body axes by ψ alone)
    for k in range(6):
        x = [rng.uniform(0.5, 2.0), *rng.uniform(-0.2, 0.2, 2), *rng.uniform(-0.05, 0.05, 3), 0, 0, 12,
             0.0, 0.0, rng.uniform(-math.pi, math.pi), *rng.uniform(-0.2, 0.2, 4), 0.0]
        add(x, list(rng.uniform(-0.2, 0.2, 4)) + [0.0], rng.uniform(0.1, 0.6), rng.uniform(-math.pi, math.pi))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mss", required=True, type=Path, help="a git clone of github.com/cybergalactic/MSS")
    ap.add_argument("--commit", default=MSS_COMMIT)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        blobs = {}
        for f in FILES:
            text = subprocess.run(["git", "-C", str(args.mss), "show", f"{args.commit}:{f}"], check=True,
                                  capture_output=True, text=True).stdout
            blobs[f] = subprocess.run(["git", "-C", str(args.mss), "rev-parse", f"{args.commit}:{f}"], check=True,
                                      capture_output=True, text=True).stdout.strip()
            (tmp / Path(f).name).write_text(text)
        src = (tmp / "npsauv.m").read_text()
        if src.count(CROSS_FLOW_LINE) != 1:
            raise SystemExit(f"npsauv.m at {args.commit} does not have the line {CROSS_FLOW_LINE!r} exactly once")
        nocf = src.replace(CROSS_FLOW_LINE, "Cdy = 0;      Cdz = 0;").replace(
            "function [xdot, U, M, B_delta] = npsauv(", "function [xdot, U, M, B_delta] = npsauv_nocf(", 1)
        (tmp / "npsauv_nocf.m").write_text(nocf)
        cs = cases()
        rows = [x + ui + [vc, beta] for x, ui, vc, beta in cs]
        (tmp / "cases.txt").write_text("\n".join(" ".join(repr(t) for t in row) for row in rows) + "\n")
        (tmp / "driver.m").write_text(DRIVER)
        subprocess.run(["octave-cli", "--no-gui", "--quiet", "driver.m"], cwd=tmp, check=True)
        out = np.loadtxt(tmp / "out.txt", ndmin=2)
        M = np.loadtxt(tmp / "M.txt")
        version = subprocess.run(["octave-cli", "--version"], capture_output=True, text=True).stdout.split("\n")[0]
    fixture = {
        "source": {"repository": "github.com/cybergalactic/MSS", "commit": args.commit, "files": blobs,
                   "evaluated_by": version, "generator": "tests/plant/make_npsauv_fixture.py"},
        "units": "x = [u v w p q r x y z phi theta psi delta_r delta_s delta_bp delta_bs n_rpm]; SI, rad, rpm",
        "M": M.tolist(),
        "cases": [{"x": x, "ui": ui, "Vc": vc, "betaVc": beta, "xdot": out[i, :17].tolist(),
                   "xdot_no_crossflow": out[i, 17:].tolist()} for i, (x, ui, vc, beta) in enumerate(cs)],
    }
    OUT.parent.mkdir(exist_ok=True)
    OUT.write_text(json.dumps(fixture, indent=1) + "\n")
    print(f"{OUT}: {len(cs)} cases from npsauv.m at {args.commit[:7]}")


if __name__ == "__main__":
    main()
