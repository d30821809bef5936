"""CommonRoad's vehicle models (``commonroad-vehicle-models``, module ``vehiclemodels``)
as the oracle: vehicle 2 adapted to the car, driven with its steering servo and speed
hold. The package is a test-only dependency (``pip install -e ".[test]"``)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ecpid.plants import ackermann
from ecpid.plants import registry as plants
from ecpid.plants.tyres import COMMONROAD_TYRE, LATERAL_ODD
from ecpid.studies.validation.drive import SAMPLE, SPEED_KI, SPEED_KP, Trace, servo_frequency

#: The oracle models: multi-body with Pacejka tyres, single-track, kinematic single-track.
MODELS = ("mb", "st", "ks")


def vehicle_parameters():
    """CommonRoad vehicle 2 (BMW 320i) adapted to the car's defaults (docs/design.md,
    section ``ecpid.studies.validation``, lists every change and why)."""
    from vehiclemodels.parameters_vehicle2 import parameters_vehicle2  # test-only dependency

    car = plants.model_parameters("ackermann_car")
    mp = ackermann.mass_properties(car)
    p = parameters_vehicle2()
    unsprung = car["mass"] - mp["chassis_mass"]
    p.m = car["mass"]
    p.m_s = mp["chassis_mass"]
    # MB's a, b place the sprung mass and are the tyres' moment arms about the centre
    # of mass at once: equal unsprung axles keep both true at a = b (the car: 70/40 kg).
    p.m_uf = p.m_ur = 0.5 * unsprung
    p.a = p.b = 0.5 * car["wheelbase"]
    p.I_z = mp["com"][0] * (car["wheelbase"] - mp["com"][0]) * car["mass"]  # m*a*b, 3344 kg m^2
    p.I_Phi_s, p.I_y_s = mp["chassis_inertia"][0], mp["chassis_inertia"][1]
    p.I_xz_s = 0.0
    p.h_s = car["wheel_radius"] + mp["chassis_com"][2]
    p.h_cg = ackermann.CG_HEIGHT
    p.T_f = p.T_r = car["track"]
    p.R_w = car["wheel_radius"]
    p.I_y_w = mp["wheel_spin_inertia"]
    half = 0.5 * car["track"]
    wheel = mp["wheel_diameter_inertia"]
    p.I_uf = 2.0 * (0.5 * p.m_uf * half**2 + wheel)
    p.I_ur = 2.0 * (0.5 * p.m_ur * half**2 + wheel)
    p.K_sf, p.K_sr = car["spring_rate_front"], car["spring_rate_rear"]
    p.K_sdf, p.K_sdr = car["damper_rate_front"], car["damper_rate_rear"]
    p.K_zt = car["tyre_vertical_rate"]
    # The car has no anti-roll elements, camber change with travel, lateral tyre
    # compliance or roll axis above the ground; its sliders are rigid sideways.
    p.K_tsf = p.K_tsr = 0.0
    p.D_f = p.D_r = p.E_f = p.E_r = 0.0
    p.K_lt = 0.0
    p.h_raf = p.h_rar = 0.0
    p.K_ras *= 20.0
    p.K_rad *= 5.0
    # Rear-wheel drive and rear-only braking, like the car's drive actuator.
    p.T_se = p.T_sb = 0.0
    # The servo, not a rate limit, shapes the steering.
    p.steering.v_max, p.steering.v_min = 100.0, -100.0
    # CommonRoad's axes are SAE (y right): the same tyre has its laterally odd terms negated.
    for key, value in COMMONROAD_TYRE.items():
        setattr(p.tire, key, -value if key in LATERAL_ODD else value)
    return p


def simulate_oracle(model: str, steer: Callable[[float], float], speed: float, duration: float) -> Trace:
    """CommonRoad model ``model`` (``MODELS``) from ``speed`` straight ahead: the car's
    steering servo (a critically damped second-order lag of the command, delayed half a
    physics step like the car's hold) gives the steering rate input, the speed hold the
    acceleration input. LSODA, tolerances far below the compared differences."""
    from vehiclemodels import init_ks, init_mb, init_st  # test-only dependency
    from vehiclemodels.vehicle_dynamics_ks import vehicle_dynamics_ks
    from vehiclemodels.vehicle_dynamics_mb import vehicle_dynamics_mb
    from vehiclemodels.vehicle_dynamics_st import vehicle_dynamics_st
    from scipy.integrate import solve_ivp

    p = vehicle_parameters()
    omega = servo_frequency()
    delay = 0.5 * ackermann.TIMESTEP
    straight = [0.0, 0.0, 0.0, speed, 0.0, 0.0, 0.0]  # x, y, steer, speed, yaw, yaw rate, slip
    x0, dynamics = {"mb": (lambda: init_mb.init_mb(straight, p), vehicle_dynamics_mb),
                    "st": (lambda: init_st.init_st(straight), vehicle_dynamics_st),
                    "ks": (lambda: init_ks.init_ks(straight[:5]), vehicle_dynamics_ks)}[model]
    x0 = list(x0())
    ns = len(x0)

    def rhs(t, x):
        delta, rate = x[2], x[ns]
        accel = SPEED_KP * (speed - x[3]) + SPEED_KI * x[ns + 1]
        f = dynamics(list(x[:ns]), [rate, accel], p)
        return [*f, omega * omega * (steer(t - delay) - delta) - 2.0 * omega * rate, speed - x[3]]

    t = np.arange(round(duration / SAMPLE)) * SAMPLE
    sol = solve_ivp(rhs, (0.0, t[-1]), [*x0, 0.0, 0.0], method="LSODA", t_eval=t,
                    max_step=0.005, rtol=1e-7, atol=1e-9)
    if not sol.success:
        raise RuntimeError(f"CommonRoad {model} did not integrate: {sol.message}")
    x = sol.y
    lr = p.b
    wheelbase = p.a + p.b
    steer_cmd = np.array([steer(ti) for ti in t])
    if model == "ks":  # reference point: rear axle; kinematic slip at the centre of mass
        yaw_rate = x[3] * np.tan(x[2]) / wheelbase
        return Trace(t, steer_cmd, yaw_rate, np.arctan(lr * np.tan(x[2]) / wheelbase), 0.0 * t, x[3])
    if model == "st":
        return Trace(t, steer_cmd, x[5], x[6], 0.0 * t, x[3] * np.cos(x[6]))
    # MB: SAE axes (y right, z down); its roll for a left turn is negative.
    return Trace(t, steer_cmd, x[5], np.arctan2(x[10], x[3]), -x[6], x[3])
