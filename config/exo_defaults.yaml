# Defaults of every node. A scenario file in scenarios/ overrides what it changes.
# Each value equals its schema's default (the ParamSpec tuples in src/exo_*/; a test
# checks every key), so a node started without this file runs the same values.
# Standard ROS 2 parameter files: usable with --ros-args --params-file by any ROS 2 tool.
# Doubles are written with a decimal point: ROS 2 reads 2 as an integer.
/**:
  ros__parameters:
    dt: 0.001                   # s, sample and control period (1 kHz)
    limits:                     # exo_trajectory and exo_controller (docs/safety.md)
      position_min: [-0.5236, -1.9199]    # hip -30 deg, knee -110 deg
      position_max: [2.0071, 0.0873]      # hip 115 deg, knee +5 deg
      velocity_max: [6.0, 8.0]            # rad/s
      enforce: false            # paper scenarios: warn only
    # exo_controller and exo_plant: how the torque goes to the leg (docs/ros2_control.md)
    command_interface: joint_command   # joint_command (JointState) | forward_effort (Float64MultiArray)
    forward_effort:
      topic: /effort_controller/commands   # a JointGroupEffortController's ~/commands

exo_plant:
  ros__parameters:
    substeps: 1                 # RK4 sub-steps per period
    clock_period: 0.025         # s of sample time between /clock messages (40 Hz)
    model:
      variant: textbook         # textbook (the two typos fixed) | paper (Eq. 3-5 as printed)
      L1: 0.54
      L2: 0.48
      r1: 0.2338
      r2: 0.241
      m1: 8.0
      m2: 3.72
      I1: 0.42
      I2: 0.07
      g: 9.8
    initial_state: reference    # on the reference position at t = 0, at rest
    disturbance:
      type: none                # none | step_torque (N m) | payload (kg)
      joint: hip
      start_time: 2.0
      magnitude: 0.5
    # The realistic leg (docs/realistic_leg.md), all off: the ideal leg of the paper.
    command_delay: 0            # whole samples before a command acts
    actuator:                   # per joint [hip, knee]; 0 = stage off
      torque_limit: [0.0, 0.0]  # N m, the drive's peak torque
      bandwidth: [0.0, 0.0]     # rad/s, first-order torque lag
      rate_limit: [0.0, 0.0]    # N m/s
    friction:
      viscous: [0.0, 0.0]       # N m s/rad
      coulomb: [0.0, 0.0]       # N m, smoothed: coulomb * tanh(q' / velocity_scale)
      velocity_scale: 0.01      # rad/s
    encoder:
      counts_per_revolution: 0  # 0 = not quantised; 14 bit = 16384
      noise: [0.0, 0.0]         # rad, standard deviation of the position noise
      seed: 0

exo_trajectory:
  ros__parameters:
    profile: cga_paper          # cga_paper (literal fit) | cga_stride (0-2 s repeated)
    duration: 8.0
    stride:
      period: 2.0
      blend: 0.5
    start_ramp: 0.0             # s, soft start from rest (0: none; the clinical_* scenarios)

exo_controller:
  ros__parameters:
    controller_type: pd_adrc    # pd_adrc | sm_adrc | st_adrc | computed_torque | pid (settable at run time)
    # Stable defaults: `exo stability` passes every paper and stride scenario with both
    # paper laws (docs/stability.md). The paper-matching configuration of the
    # interpretation study is the paper_match_* scenarios; it is unstable in windows
    # (docs/findings.md).
    b0_mode: inertia            # inertia (u = M_hat(q) v) | scalar (the paper's SISO form, b0 below)
    b0: [0.313262, 3.495754]    # scalar mode: 1/M_ii at the reference's q(0), textbook model
    # wc = 40 rad/s: kp = wc^2, kd = 2 wc, w0 = 4 wc. With the paper's wc = 24.5 (the
    # paper_match_* scenarios) PD-ADRC takes clinical_stride's knee past its +5 deg
    # limit at t = 1.89 s (docs/findings.md).
    eso:
      bandwidth: [160.0, 160.0]   # w0 = 4 wc
      discretization: zoh       # zoh (current observer) | euler
    pd:                         # PD-ADRC (exo_controller/laws/pd_adrc.py)
      kp: [1600.0, 1600.0]
      kd: [80.0, 80.0]
      feedforward: false        # true: u0 = yd'' + kp e + kd e' (false: the paper's form)
    sm:                         # SM-ADRC (exo_controller/laws/sm_adrc.py)
      K: [20.0, 100.0]          # the paper's
      c: [40.0, 40.0]           # 1/s; the paper's [0.1, 0.01] leave a slow unstable mode
      switching: sat            # sat | tanh | sign (the paper's: bang-bang at 1 kHz)
      boundary_layer: [0.5, 1.0]  # rad/s; thinner layers chatter (exo stability: |z| > 1)
    st:                         # super-twisting ADRC (exo_controller/laws/st_adrc.py)
      c: [24.5, 24.5]           # 1/s, sliding surface s = e' + c e
      k1: [8.2, 13.4]           # 1.5 sqrt(L), L = [30, 80] rad/s^3 (Levant 2003)
      k2: [33.0, 88.0]          # 1.1 L
      boundary_layer: [0.055, 0.147]  # rad/s, phi of the linear analysis only
    ct:                         # computed torque (exo_controller/laws/computed_torque.py)
      kp: [600.0, 600.0]        # wc^2, the paper's wc = 24.5 rad/s
      kd: [49.0, 49.0]          # 2 wc
    pid:                        # joint PID with anti-windup (exo_controller/laws/pid.py)
      kp: [5580.0, 515.0]       # N m/rad: triple pole at -24.5 rad/s on M11, M22
      ki: [45600.0, 4210.0]     # N m/(rad s)
      kd: [228.0, 21.0]         # N m s/rad
      tracking_time: [0.07, 0.07]  # s, back-calculation Tt = sqrt(Ti Td)
    torque_limit: [500.0, 500.0]  # N m; high enough not to bind in the paper scenarios
    switch:
      blend_time: 0.1           # s, torque handed over from the old law's to the new law's (0: at 5 N m per sample)
    nominal_model:              # the controller's model; defaults: the plant's (Table I)
      variant: textbook
      L1: 0.54
      L2: 0.48
      r1: 0.2338
      r2: 0.241
      m1: 8.0
      m2: 3.72
      I1: 0.42
      I2: 0.07
      g: 9.8
    nominal_mismatch:           # % by which [thigh, shank] differ from nominal_model (-90..900)
      mass: [0.0, 0.0]          # m1, m2
      com: [0.0, 0.0]           # r1, r2
      inertia: [0.0, 0.0]       # I1, I2

exo_metrics:
  ros__parameters:
    publish_period: 0.1         # s, running indices on /exo/metrics
