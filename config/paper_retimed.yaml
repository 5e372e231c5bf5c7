# The paper's path with singularity-consistent timing (Briot & Arakelian): at each type-II
# crossing the acceleration of A perpendicular to the lined-up distal links vanishes, so the
# MAIN drives alone pass with bounded torque: no auxiliary drive needed. Values not given here
# are the paper's (the parameter defaults, see pmech_ros/core/params.py).
/**:
  ros__parameters:
    control:
      working_mode: out-out
      main_law: task
    supervisor:
      strategy: main_only
    trajectory:
      kind: sine
      amplitude: [0.0, 0.7]
      retime: true
