"""Figures of the Fig. 2 kinematic closed loops quoted in the control report (not a test).

Run:  .venv/bin/python tests/control/fig2_kinematic_report.py
"""

import numpy as np
from control_truth import CAMERA, K_HAT, closed_loop, fig2_initial_pose, pixel_of
from test_control_loop import DT, LAWS, POINTS, straight_line_deviation

from dvs_core.control import Controller, ControllerOptions, converged


def main() -> None:
    for point, m_star in POINTS.items():
        goal = pixel_of(m_star)
        for law, cfg in LAWS.items():
            for sign in (1.0, -1.0):
                ctl = Controller(K_HAT, goal, options=ControllerOptions(dt=DT, **cfg))
                run = closed_loop(ctl, fig2_initial_pose(), m_star, 400, sign)
                trans, angle = run.pose_error(-1)
                k_conv = next((k for k, o in enumerate(run.outputs) if converged(o.eps, 0.01, 0.01)), None)
                line = f"{point:9s} {law:12s} sign {sign:+.0f}: {len(run.outputs)} steps, "
                line += f"final |t| {trans:.2e} m, "
                line += f"θ {np.degrees(angle):.2e}°, |ε| {np.linalg.norm(run.eps[-1]):.2e}"
                if sign > 0:
                    track = max(np.linalg.norm(o.actual_px - o.planned_px) for o in run.outputs)
                    line += f", ‖ε‖<0.01 at k={k_conv}, line dev {straight_line_deviation(run, goal):.1f} px"
                    line += f", tracking {track:.1f} px" if law == "planned" else ""
                print(line)
    print("true α =", CAMERA.au, "px; K̂ =", K_HAT.au, "/", K_HAT.av, "px; dt =", DT)


if __name__ == "__main__":
    main()
