"""The walk's parameters: step timing, step limits, CoM height, feedback gains."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class WalkParams:
    # timing (s); placo's DCM/LIPM pattern generator samples the plan at single_support / timesteps
    single_support: float = 0.30
    single_support_timesteps: int = 6
    double_support_ratio: float = 0.3  # of single_support
    startend_ratio: float = 1.5  # start and end double support, in double supports
    planned_timesteps: int = 200
    # geometry (m): placo's ZMP polygon is smaller than the real 0.16 x 0.088 sole (trap 1: overlap clipping)
    com_height: float = 0.26
    trunk_pitch: float = 0.0
    foot_height: float = 0.02
    feet_spacing: float = 0.10
    foot_length: float = 0.12
    foot_width: float = 0.06
    zmp_margin: float = 0.01
    # NAO-like step limits (m, rad)
    max_dx_forward: float = 0.07
    max_dx_backward: float = 0.04
    max_dy: float = 0.05
    max_dtheta: float = 0.4
    # control
    control_dt: float = 0.02  # the IK solves every control_dt ...
    actuator_dt: float = 0.01  # ... and the actuator targets, interpolated, change every actuator_dt
    # replanning from the measured pose: skip when the target moved less than this
    replan_min_m: float = 0.001
    replan_min_rad: float = 0.005
    # ... and never move the remaining footsteps by more than this at once
    replan_max_m: float = 0.03
    replan_max_rad: float = 0.15
    # the last swing foot lands a little beyond its target (momentum; no replan can
    # correct the last step): aim the plan this far short, along the move (m, robot frame)
    # (calibrated on the thesis's actions with the estimator closing the loop, against ground truth)
    final_bias_m: float = 0.0092
    final_bias_m_per_rad: float = -0.0054  # ... less when the move turns
    final_bias_y_per_rad: float = 0.0015  # and a turn's last step lands a little to the outside
    final_bias_back_m: float = 0.025  # a backward walk's last steps fall short: aim this much further
    settle_s: float = 0.3
    # standing balance (walk/balance.py): ankle offset (rad) per rad of torso tilt and per rad/s of
    # its rate, from the IMU; measured on 0.2 s shoves (bench/bench_sim.py)
    ankle_pitch_kp: float = 0.5
    ankle_pitch_kd: float = 0.1
    ankle_roll_kp: float = -0.5  # (-1 and beyond oscillate)
    ankle_roll_kd: float = 0.0
    ankle_trigger_rad: float = 0.05  # ... engaged beyond this tilt from where it began to stand
    ankle_trigger_rad_s: float = 1.0  # ... or this torso rate (settling after a walk: < 0.02 rad, 0.55 rad/s)
    # capture steps (walk/capture.py): a shove that sends the DCM away from the plan is caught by stepping.
    # While walking, the DCM's departure is judged from the IMU alone (a stiff robot pushed off its plan
    # tips as one body: com_height * tilt + com_height / omega * rate), forwards and sideways; the unshoved walk
    # never reached it in the bench's 1000 random actions (seed 0) and 0.94 of it at most in 300 more (seeds 7, 11)
    capture_trigger_m: float = 0.065  # 0 turns capture steps off
    # ... sideways (4.2 cm fired on unshoved sideways walks, 0.2 m to the left: the bench's three-way table took
    # a capture step and fell after it open loop and with the estimator, 1 walk in 20 each; unshoved walks sway
    # 4.6 cm at most sideways, 6.1 forwards, and reach 0.95 of the trigger at 5 cm: 1080 walks, seeds 1-3, the
    # five moves and 0.2 m to the right; a 6-robot grid mid-walk at 12-18 N: 262 of 336 up at 5 cm,
    # 250 at 6.5 cm, 257 at 4.2 cm)
    capture_trigger_lateral_m: float = 0.05
    capture_rate_alpha: float = 0.5  # low-pass of the gyro's rate per control period
    # ... or a push forwards read from the accelerometer beyond what the feet's centre of pressure explains
    # (capture.py, PushObserver), held this many control periods (0 m/s^2: not read). A 20 N shove forwards reads
    # 4-5; unshoved, 2.5 m/s^2 fired 44-84 times in 300 actions, 3 and 4 never in 1200 (the thesis's moves,
    # backwards and sideways, drawn floors)
    capture_push_m_s2: float = 4.0
    capture_push_periods: int = 3
    capture_standing_margin_m: float = -0.01  # standing: a step once the sensed DCM is this near the soles' edge
    capture_step_s: float = 0.20  # a step from the floor lands this long after it starts
    capture_airborne_s: float = 0.20  # ... a foot already in the air
    capture_airborne_m: float = 0.005  # a sole this high is in the air
    capture_zmp_margin: float = 0.01  # the commanded ZMP stays this far inside the soles
    capture_lateral_m: float = 0.03  # from both feet: the foot on the DCM's side steps, beyond this
    capture_reach_forward_m: float = 0.12  # the landing ankle from the support ankle
    capture_reach_backward_m: float = 0.16
    capture_width_min_m: float = 0.09
    capture_width_max_m: float = 0.20
    capture_foot_height_m: float = 0.015
    capture_retarget_until: float = 0.6  # the landing spot follows the DCM until this share of the swing
    capture_touch_tau: float = 0.5  # from this share of the swing on, a swing foot the FSRs feel ...
    capture_touch_n: float = 20.0  # ... carrying this much (N) has landed
    capture_dcm_gain: float = 1.0  # settling: the ZMP leads the DCM towards the feet's middle
    capture_settle_s: float = 0.4
    capture_settle_inside_m: float = 0.05  # settling: the CoM stops over the DCM, this far inside the soles
    capture_settle_max_s: float = 1.5
    capture_max_steps: int = 3
    capture_tidy_s: float = 0.8  # back to the stand's stance: each move of the quasi-static step
    capture_tidy_m: float = 0.01  # ... unless the feet are that close to it already
    capture_ease_s: float = 0.3  # then into the stand's joint angles
    capture_inside_m: float = 0.0  # a DCM less far inside the soles than this takes another step
    capture_max_recoveries: int = 2  # per action
    # tipping sideways while recovering, the arm away from the tilt swings out to this shoulder roll (rad, the
    # NAO's 1.33 at most; 0: the arms stay), the other one in to this (0.31 at most)
    capture_arm_out_rad: float = 1.3
    capture_arm_in_rad: float = 0.3
    capture_full_torque: bool = True  # the servos may give their stall torque while recovering (as getting up)
