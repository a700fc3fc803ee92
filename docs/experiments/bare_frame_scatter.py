"""How much does the uncontrolled frame's response scatter over short stationary random records?

``python docs/experiments/bare_frame_scatter.py [--records 4] [--rms 0.15]``

The stress cases normalise every controller by the uncontrolled frame under the same records (the benchmark
ratios J). The reference frame's first mode has 0.5% damping of its own, so its response's correlation time
(1 / (zeta1 omega1), about 28 s) is long against a record: the RMS of one 120 s window scatters widely around the
stationary value. This runs the bare frame on ``--records`` Kanai-Tajimi records of 1200 s (seeds 100, 101, ...)
and prints, per record, the top-floor RMS over 5-125 s and over the first 60 s, each over the RMS after 200 s
(the stationary value of that record). Seconds on 2 cores; nothing is written.
"""

from __future__ import annotations

import argparse

import numpy as np

from sysid.control import NoDamper, reference_frame
from sysid.control.excitation import kanai_tajimi
from sysid.control.simulate import ClosedLoop, random_scenario


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--records", type=int, default=4)
    ap.add_argument("--rms", type=float, default=0.15, help="ground acceleration RMS [m/s^2]")
    args = ap.parse_args()
    cl = ClosedLoop(reference_frame())
    print("seed  RMS(5-125 s) / stationary  RMS(0-60 s) / stationary")
    for k in range(args.records):
        rec = kanai_tajimi(1200.0, cl.dt, seed=100 + k, rms=args.rms)
        r = cl.run([random_scenario(NoDamper(), rec, t_transient=0.0, record=True)])[0].response
        x, t = r.x[:, -1], r.time
        ref = np.sqrt(np.mean(x[t > 200.0] ** 2))
        a = np.sqrt(np.mean(x[(t > 5.0) & (t < 125.0)] ** 2)) / ref
        b = np.sqrt(np.mean(x[t < 60.0] ** 2)) / ref
        print(f"{100 + k:4d}  {a:26.3f}  {b:26.3f}")


if __name__ == "__main__":
    main()
