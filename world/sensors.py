"""On-board sensor models: gyro, compass, wheel odometry, absolute position fix (ALGORITHMS.md §4).

STUB: field names of SensorNoise are fixed; the models are being written.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SensorNoise:
    gyro_noise_density: float = 0.03  # white noise [deg/s/sqrt(Hz)]
    gyro_bias_walk: float = 0.005  # bias random walk [deg/s/sqrt(s)]
    compass_sigma: float = 1.0  # white noise [deg]
    compass_disturbance: float = 2.0  # slowly varying disturbance, stationary std [deg]
    compass_disturbance_tau: float = 30.0  # disturbance correlation time [s]
    wheel_scale_error: float = 0.005  # per-wheel scale error, std of a fixed factor [-]
    wheel_noise: float = 0.002  # odometry noise [m/sqrt(m)]
    slip_rate: float = 0.02  # slip events per metre travelled [1/m]
    fix_rate: float = 2.0  # absolute position fix rate [Hz]; 0 disables the fix
    fix_sigma: float = 0.05  # [m]
    fix_outlier_prob: float = 0.05  # [-]
