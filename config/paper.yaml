# The paper's scenario (000_8713532a6dfcaa2e, §3): x = 0, y = 0.7 sin t, m = 7 kg,
# L1 = L2 = 0.5 m, D = (-0.4, 0), C = (0.4, 0), zeta = sqrt(2)/2, 0.05 s -> gamma0 7200, gamma1 120.
# ROS params format: the same file feeds every node (--ros-args --params-file config/paper.yaml).
/**:
  ros__parameters:
    geometry:
      base_left: [-0.4, 0.0]     # D, m
      base_right: [0.4, 0.0]     # C, m
      l1_left: 0.5               # DB, m
      l2_left: 0.5               # BA, m
      l1_right: 0.5              # CE, m
      l2_right: 0.5              # EA, m
      q_offset: [0.0, 0.0]       # rad
      laser_mirror: [0.0, -0.3]  # F, m
    dynamics:
      mass: 7.0                  # kg
      # J is not given by the paper (ERRATA 8). 0.01 kg m^2: a 0.5 m aluminium tube of ~1 kg
      # about its end (m L^2 / 3 = 0.083) would be larger; a light carbon link (0.1 kg, 0.0083)
      # plus a servo rotor reflected through a small gearbox gives ~0.01. `pmech simulate
      # --set dynamics.rotor_inertia=[0.1,0.1]` shows the dependence.
      rotor_inertia: [0.01, 0.01]
      gravity: [0.0, 0.0]        # horizontal cutting table
      viscous_friction: [0.0, 0.0]
    control:
      # out-out (the Lambda posture) is the mode in which the test law crosses a type-II
      # singularity with exploding torque (t = 0.775 s and 2.366 s); in-in crosses too
      # (t = 0.290 s, 2.852 s) but there the acceleration is along the lined-up links.
      working_mode: out-out
      zeta: 0.7071067811865476
      settling_time_s: 0.05
    supervisor:
      strategy: handover
      # Main drives 60 N m: ~35x the regular-region peak (1.7 N m for |t - crossing| > 0.3 s).
      torque_limit_nm: 60.0
      aux_torque_limit_nm: 20.0
      handover_torque_nm: 30.0   # half the limit: room for the bumpless blend
      return_torque_nm: 15.0
      min_dwell_s: 0.02
      ramp_s: 0.005
      max_switch_step_nm: 10.0
      aux_min_sigma: 0.05
      main_min_sigma: 0.2
      redundant_weights: [1.0, 1.0]
      watchdog_s: 0.05             # s; measured worst latency 16 ms (5 processes, 2 cores)
    trajectory:
      kind: sine
      center: [0.0, 0.0]
      amplitude: [0.0, 0.7]
      omega: 1.0
      retime: false
    simulation:
      rate_hz: 1000.0
      duration_s: 3.141592653589793   # half period: y = 0 -> 0.7 m -> 0
      substeps: 1
      initial_offset: [0.0, 0.0]
      timing: lockstep
