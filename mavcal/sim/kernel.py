"""The simulator's per-control-cycle loop: plant physics and driver firmware, JIT-compiled.

One call advances the motor ``n_steps`` control cycles of ``dt`` seconds and records every
``decimation``-th cycle. The state, parameters and output live in flat float64 arrays indexed
by the constants below so that numba compiles one tight loop (hundreds of times real time).

Plant, per cycle (semi-implicit Euler at the firmware loop rate):
    J * dω/dt = Kt(T) * i * (1 + ripple(6, 12 x electrical)) - τ_hold(θ) - τ_friction
with τ_hold = cogging (scaled by magnet strength squared) + gravity load; friction is the
Karnopp stick-slip model: stuck while |drive torque| <= stiction, else Coulomb + Stribeck +
viscous. Firmware: encoder (quantization, eccentricity, noise) -> PLL estimator -> position P
-> velocity PI -> feedforward table -> current limit (and the bus voltage against back-EMF) -> first-order current loop with PWM
resolution dither and dead-time residual -> current sensor (noise, and the PWM current ripple
V_bus / (4 L f_pwm) peak-to-peak, sampled at a carrier phase the loop is not aligned to) -> faults
that disarm.
"""

from __future__ import annotations

import math

import numba
import numpy as np

# --- state vector indices ---------------------------------------------------------------
S_THETA = 0  # true rotor angle [rad], multi-turn
S_OMEGA = 1  # true rotor velocity [rad/s]
S_STUCK = 2  # 1 while static friction holds the rotor
S_CURRENT = 3  # actual q-axis current [A]
S_TEMP = 4  # winding temperature [degC]
S_TIME = 5  # simulated time [s]
S_POS_EST = 6  # PLL position estimate [rad]
S_VEL_EST = 7  # PLL velocity estimate [rad/s]
S_VEL_INT = 8  # velocity integrator [A]
S_POS_SP = 9  # position setpoint [rad]
S_VEL_SP = 10  # velocity setpoint / feedforward [rad/s]
S_EFFORT_SP = 11  # effort setpoint in effort mode, or feedforward otherwise [A]
S_MODE = 12  # 0 idle, 1 position, 2 velocity, 3 effort
S_ARMED = 13
S_FAULT = 14  # fault bit mask
S_COMP_ON = 15  # feedforward table enabled
S_INJECT_OC = 16  # test hook: make the next current reading exceed the trip level
S_MOVE_ON = 17  # 1 while a MOVE runs the position setpoint toward S_MOVE_TARGET
S_MOVE_TARGET = 18  # where the move ends, exactly [rad]
S_MOVE_SPEED = 19  # cruise speed of the move [rad/s], > 0
S_MOVE_ACCEL = 20  # acceleration limit of the move [rad/s^2]; 0 = none (a speed step)
N_STATE = 21

MODE_IDLE, MODE_POSITION, MODE_VELOCITY, MODE_EFFORT = 0, 1, 2, 3

FAULT_OVERCURRENT = 1
FAULT_OVERTEMPERATURE = 2
FAULT_POSITION_ERROR = 4

# --- parameter vector indices -----------------------------------------------------------
(P_DT, P_INERTIA, P_KT, P_MAGNET_TC, P_R0, P_RTH, P_CTH, P_TAMB, P_STICTION, P_COULOMB,
 P_VISCOUS, P_STRIBECK, P_GRAVITY, P_GRAVITY_PHASE, P_CPR, P_ENC_NOISE, P_ECC, P_ECC_PHASE,
 P_POS_GAIN, P_VEL_GAIN, P_VEL_INT_GAIN, P_PLL_KP, P_PLL_KI, P_CURRENT_ALPHA, P_CURRENT_LIMIT,
 P_OC_TRIP, P_TEMP_LIMIT, P_POS_ERR_LIMIT, P_POLE_PAIRS, P_RIPPLE6, P_RIPPLE12, P_RIPPLE6_PHASE,
 P_RIPPLE12_PHASE, P_DEADTIME_A, P_CURRENT_BW, P_PWM_DITHER_A, P_CURRENT_NOISE, P_VBUS,
 P_PWM_RIPPLE_A) = range(39)
N_PARAM = 39

# --- output columns ---------------------------------------------------------------------
O_TIME, O_ANGLE, O_VELOCITY, O_EFFORT, O_CURRENT, O_VBUS, O_TEMP, O_FAULT, O_SETPOINT, O_FEEDFORWARD = range(10)
N_OUT = 10

TWO_PI = 2.0 * math.pi


@numba.njit(cache=True)
def _next_u64(rng):
    """splitmix64: a small, fast, per-motor generator (numba's global RNG would be shared)."""
    rng[0] = rng[0] + np.uint64(0x9E3779B97F4A7C15)
    z = rng[0]
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@numba.njit(cache=True)
def _uniform(rng):
    return (_next_u64(rng) >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@numba.njit(cache=True)
def _normal(rng):
    u1 = _uniform(rng)
    if u1 < 1e-300:
        u1 = 1e-300
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(TWO_PI * _uniform(rng))


@numba.njit(cache=True)
def table_lookup(table, angle_rad):
    """Linear interpolation of a periodic table over one revolution, wrapping at 2*pi."""
    size = table.shape[0]
    x = (angle_rad / TWO_PI) % 1.0 * size
    i0 = int(math.floor(x))
    frac = x - i0
    i0 = i0 % size
    i1 = (i0 + 1) % size
    return table[i0] + frac * (table[i1] - table[i0])


@numba.njit(cache=True)
def run(state, p, cog_orders, cog_amps, cog_phases, table, rng, n_steps, decimation, average, out):
    """Advance ``n_steps`` cycles; write one row per ``decimation`` cycles to ``out``.

    Returns the number of rows written. The loop does not stop at a fault: like a real
    driver, it disarms and keeps reporting (the rotor coasts). With ``average`` each row is
    the mean of its ``decimation`` cycles (a boxcar anti-aliasing filter; the fault mask is
    the last cycle's, faults being sticky), else the last cycle of each group. ``rng`` holds
    two generator states: [0] for the noise, [1] for the PWM carrier phase (so adding the
    carrier did not change any noise sequence).
    """
    dt = p[P_DT]
    carrier = rng[1:2]
    n_cog = cog_orders.shape[0]
    rows = 0
    acc = np.zeros(N_OUT)
    row = np.zeros(N_OUT)
    for step in range(n_steps):
        theta = state[S_THETA]
        omega = state[S_OMEGA]

        # Encoder: eccentricity (order-1 angle error), noise, quantization to counts.
        enc = theta + p[P_ECC] * math.sin(theta + p[P_ECC_PHASE])
        counts = math.floor(enc / TWO_PI * p[P_CPR] + p[P_ENC_NOISE] * _normal(rng) + 0.5)
        angle = counts * TWO_PI / p[P_CPR]

        # PLL position/velocity estimator, as motor-driver firmware runs it.
        state[S_POS_EST] += dt * state[S_VEL_EST]
        err = angle - state[S_POS_EST]
        state[S_POS_EST] += dt * p[P_PLL_KP] * err
        state[S_VEL_EST] += dt * p[P_PLL_KI] * err

        mode = int(state[S_MODE])
        feedback = 0.0
        feedforward = 0.0
        i_cmd = 0.0
        if state[S_ARMED] > 0.5:
            limit = p[P_CURRENT_LIMIT]
            if mode == MODE_EFFORT:
                feedback = state[S_EFFORT_SP]
            else:
                if mode == MODE_POSITION:
                    if state[S_MOVE_ON] > 0.5:
                        _move_step(state, dt)
                    else:
                        state[S_POS_SP] += state[S_VEL_SP] * dt
                    vel_cmd = p[P_POS_GAIN] * (state[S_POS_SP] - state[S_POS_EST]) + state[S_VEL_SP]
                    if abs(state[S_POS_SP] - angle) > p[P_POS_ERR_LIMIT]:
                        state[S_FAULT] = float(int(state[S_FAULT]) | FAULT_POSITION_ERROR)
                else:
                    vel_cmd = state[S_VEL_SP]
                vel_err = vel_cmd - state[S_VEL_EST]
                vint = state[S_VEL_INT] + p[P_VEL_INT_GAIN] * dt * vel_err
                state[S_VEL_INT] = min(max(vint, -limit), limit)  # anti-windup
                feedback = p[P_VEL_GAIN] * vel_err + state[S_VEL_INT] + state[S_EFFORT_SP]
            if state[S_COMP_ON] > 0.5:
                feedforward = table_lookup(table, angle)
            # The bridge can only drive current against back-EMF up to its phase voltage.
            headroom = max(0.0, (p[P_VBUS] / math.sqrt(3.0) - abs(omega) * p[P_KT] / 1.5) / p[P_R0])
            limit = min(limit, headroom)
            i_cmd = min(max(feedback + feedforward, -limit), limit)

        # Current loop: first-order lag, PWM-resolution dither, dead-time residual the loop
        # cannot reject at the 6th electrical harmonic (grows with electrical speed).
        if state[S_ARMED] > 0.5:
            i = state[S_CURRENT] + p[P_CURRENT_ALPHA] * (i_cmd - state[S_CURRENT])
        else:
            i = 0.0
        state[S_CURRENT] = i
        elec = p[P_POLE_PAIRS] * theta
        i_act = i
        if state[S_ARMED] > 0.5:
            w6 = 6.0 * p[P_POLE_PAIRS] * abs(omega)
            leak = min(1.0, w6 / p[P_CURRENT_BW])
            i_act += p[P_DEADTIME_A] * leak * math.cos(6.0 * elec)
            i_act += p[P_PWM_DITHER_A] * (2.0 * _uniform(rng) - 1.0)
        i_meas = i_act + p[P_CURRENT_NOISE] * _normal(rng)
        if state[S_ARMED] > 0.5:
            # PWM current ripple: a triangle at f_pwm, far above the mechanical bandwidth (the
            # torque's cycle average is unaffected), sampled by the current sensor at a carrier
            # phase that drifts against the control loop: uniform within +-half peak-to-peak.
            i_meas += p[P_PWM_RIPPLE_A] * (2.0 * _uniform(carrier) - 1.0)
        if state[S_INJECT_OC] > 0.5:
            i_meas = 1.2 * p[P_OC_TRIP]
            state[S_INJECT_OC] = 0.0

        # Torque: magnets weaken with temperature (Kt linearly, cogging ~ flux squared).
        strength = 1.0 + p[P_MAGNET_TC] * (state[S_TEMP] - 25.0)
        kt = p[P_KT] * strength
        ripple = 1.0 + p[P_RIPPLE6] * math.cos(6.0 * elec + p[P_RIPPLE6_PHASE]) \
            + p[P_RIPPLE12] * math.cos(12.0 * elec + p[P_RIPPLE12_PHASE])
        tau_motor = kt * i_act * ripple
        tau_cog = 0.0
        for k in range(n_cog):
            tau_cog += cog_amps[k] * math.cos(cog_orders[k] * theta + cog_phases[k])
        tau_hold = tau_cog * strength * strength + p[P_GRAVITY] * math.cos(theta + p[P_GRAVITY_PHASE])
        drive = tau_motor - tau_hold

        # Karnopp stick-slip friction: stuck rotor stays exactly still inside the band.
        stiction = p[P_STICTION]
        coulomb = p[P_COULOMB]
        if state[S_STUCK] > 0.5 or omega == 0.0:
            if abs(drive) <= stiction:
                omega_new = 0.0
                state[S_STUCK] = 1.0
            else:
                state[S_STUCK] = 0.0
                omega_new = dt * (drive - math.copysign(coulomb, drive)) / p[P_INERTIA]
        else:
            v = omega / p[P_STRIBECK]
            level = coulomb + (stiction - coulomb) * math.exp(-v * v)
            tau_f = -math.copysign(level, omega) - p[P_VISCOUS] * omega
            omega_new = omega + dt * (drive + tau_f) / p[P_INERTIA]
            if omega_new * omega <= 0.0 and abs(drive) <= stiction:
                omega_new = 0.0  # velocity reversal inside the stiction band: stick
                state[S_STUCK] = 1.0
        state[S_OMEGA] = omega_new
        state[S_THETA] = theta + omega_new * dt

        # Winding temperature from I^2 R heating (copper resistance rises with temperature).
        r = p[P_R0] * (1.0 + 0.00393 * (state[S_TEMP] - 25.0))
        power = 1.5 * r * i_act * i_act
        state[S_TEMP] += dt * (power - (state[S_TEMP] - p[P_TAMB]) / p[P_RTH]) / p[P_CTH]

        # Faults disarm the bridge.
        fault = int(state[S_FAULT])
        if abs(i_meas) > p[P_OC_TRIP]:
            fault |= FAULT_OVERCURRENT
        if state[S_TEMP] > p[P_TEMP_LIMIT]:
            fault |= FAULT_OVERTEMPERATURE
        if fault != 0 and state[S_ARMED] > 0.5:
            state[S_ARMED] = 0.0
            state[S_MODE] = MODE_IDLE
            state[S_VEL_INT] = 0.0
        state[S_FAULT] = float(fault)

        state[S_TIME] += dt
        row[O_TIME] = state[S_TIME]
        row[O_ANGLE] = angle
        row[O_VELOCITY] = state[S_VEL_EST]
        row[O_EFFORT] = feedback if state[S_ARMED] > 0.5 else 0.0
        row[O_CURRENT] = i_meas
        row[O_VBUS] = p[P_VBUS]
        row[O_TEMP] = state[S_TEMP]
        row[O_FAULT] = state[S_FAULT]
        row[O_SETPOINT] = state[S_POS_SP]
        row[O_FEEDFORWARD] = feedforward
        if average:
            acc += row
        if (step + 1) % decimation == 0 and rows < out.shape[0]:
            if average:
                out[rows, :] = acc / decimation
                out[rows, O_FAULT] = state[S_FAULT]
                acc[:] = 0.0
            else:
                out[rows, :] = row
            rows += 1
    return rows


@numba.njit(cache=True)
def _move_step(state, dt):
    """One cycle of a MOVE: the setpoint speeds up (at most S_MOVE_ACCEL, 0 = at once) to
    S_MOVE_SPEED toward S_MOVE_TARGET, slows so that it can stop there, and lands exactly on
    it in the cycle it would reach or pass it (then the move ends, velocity feedforward 0)."""
    remaining = state[S_MOVE_TARGET] - state[S_POS_SP]
    sign = 1.0 if remaining >= 0.0 else -1.0
    accel = state[S_MOVE_ACCEL]
    speed = state[S_MOVE_SPEED]
    if accel > 0.0:
        # the fastest speed from which braking at `accel`, cycle by cycle, stops within `remaining`
        half = 0.5 * accel * dt
        stop = math.sqrt(half * half + 2.0 * accel * abs(remaining)) - half
        speed = min(state[S_VEL_SP] * sign + accel * dt, speed, stop)
    if abs(remaining) <= speed * dt:
        state[S_POS_SP] = state[S_MOVE_TARGET]
        state[S_VEL_SP] = 0.0
        state[S_MOVE_ON] = 0.0
    else:
        state[S_VEL_SP] = sign * speed
        state[S_POS_SP] += state[S_VEL_SP] * dt
