"""One design, analysed at full resolution: contour, J1, J2, trajectory, states."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import moment, regions


@dataclass
class Analysis:
    geometry: object
    grid: moment.Grid
    R: np.ndarray                  # (T, A, Bn) r_GP, mm
    J1: float                      # mm rad, eq. (2)
    J2: float                      # rad, eq. (3), both legs
    traj_front_deg: np.ndarray     # theta = -180 .. +180 inclusive (T + 1 samples)
    traj_rear_deg: np.ndarray
    regions: list
    resolution_deg: float

    @property
    def mean_arm(self) -> float:
        """J1 / 2 pi: the average moment arm over one turn, mm."""
        return self.J1 / (2 * np.pi)

    @property
    def theta_deg(self) -> np.ndarray:
        return np.append(np.degrees(self.grid.theta), 180.0)

    def range_of_motion(self):
        """Degrees each leg sweeps along the idealized trajectory."""
        return (float(np.ptp(self.traj_front_deg)), float(np.ptp(self.traj_rear_deg)))

    def max_slope(self):
        """Largest leg speed the trajectory asks for, deg of leg per deg of body.

        Measured over windows no shorter than the sensor's resolution span
        (2 x resolution): the raw argmin is piecewise constant with jumps, and
        the paper reads its slope the same coarse way ("55 deg over pi/3").
        """
        w = int(round(2 * self.resolution_deg / (360.0 / len(self.grid.theta))))
        best = 0.0
        for traj in (self.traj_front_deg, self.traj_rear_deg):
            for win in range(max(1, w), len(traj)):
                d = np.abs(traj[win:] - traj[:-win]).max() / (win * 360.0 / len(self.grid.theta))
                best = max(best, float(d))
        return best

    def summary(self) -> dict:
        rf, rr = self.range_of_motion()
        return {
            "J1_mm_rad": round(self.J1, 2),
            "mean_moment_arm_mm": round(self.mean_arm, 2),
            "J2_rad": round(self.J2, 3),
            "range_of_motion_deg": {"front": round(rf, 1), "rear": round(rr, 1)},
            "max_leg_slope_deg_per_deg": round(self.max_slope(), 3),
            "states": [{"name": r.name, "from_deg": r.start_deg, "to_deg": r.end_deg,
                        "front_deg": r.front_deg, "rear_deg": r.rear_deg,
                        "mean_r_GP_mm": round(r.mean_r_mm, 2)} for r in self.regions],
        }


def analyse(geometry, front_range=(-10.0, 45.0), rear_range=(-10.0, 45.0), step_deg=1.0,
            resolution_deg=None, n_states=3, tol_mm=0.01):
    """Full-resolution analysis of one geometry within the legs' mechanical ranges."""
    grid = moment.Grid.make(step_deg, front_range, rear_range, step_deg)
    robot = moment.Robot.single(geometry)
    R = moment.r_gp(robot, grid)
    J1 = float(moment.j1(R, grid.dtheta)[0])
    J2, tf, tr = moment.trajectory(R, grid, tol=tol_mm)
    res = geometry.resolution_deg if resolution_deg is None else resolution_deg
    regs = regions.discretise(R[0], grid, res, n_states)
    return Analysis(geometry, grid, R[0], J1, J2, np.degrees(tf), np.degrees(tr), regs, res)
