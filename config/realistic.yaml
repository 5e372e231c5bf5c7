# The paper's scenario on a mechanism as built (plant.*, core/imperfect.py): what a servo
# five-bar with direct drives and absolute encoders is like. The controller keeps the paper's
# model (it does not know these values); values not given here are the paper's (the
# parameter defaults, pmech_ros/core/params.py). Alone: `pmech simulate --config
# realistic.yaml`; over another config: `--config that.yaml --config realistic.yaml`.
/**:
  ros__parameters:
    plant:
      mass_error_kg: 0.35                      # a 5 % heavier payload (7.35 kg)
      rotor_inertia_error: [0.002, -0.0015]    # J off by +20 % / -15 % (kg m^2)
      viscous_friction_error: [0.05, 0.04]     # bearings and seals, N m s/rad
      coulomb_friction_error: [0.3, 0.25]      # N m (the model has none)
      # machined links and bases +-50 um, zero offsets after homing +-0.2 mrad
      geometry_error: [3.0e-5, -2.0e-5, -4.0e-5, 2.5e-5, 5.0e-5, -3.0e-5, -2.0e-5, 4.0e-5,
                       1.5e-4, -1.0e-4]
      encoder_counts: [8388608.0, 1048576.0]   # 23-bit main, 20-bit elbow encoders
      encoder_noise_rad: [2.0e-7, 1.0e-6]      # sigma, main and elbow set
      velocity_filter_hz: 300.0                # rates differentiated from the counts
      compliance_rad_per_nm: 1.0e-7            # q and phi disagree by ~1-3 um at 20-60 N m
      measurement_delay_steps: 1               # one period to read the encoders ...
      actuation_delay_steps: 1                 # ... and one to apply the torque
      torque_lag_s: 2.0e-4                     # current loop, ~800 Hz
      seed: 1
    control:
      # what the cell's engineer sets for this hardware (not the plant: the controller's own)
      measurement_delay_steps: 1               # the drives' one-period encoder latency
      main_law: task                           # feedback not amplified as 1/sigma^2 near type II
      velocity_filter_hz: 300.0                # the drives' rate filter: the reference passes it too
      disturbance_observer_hz: 40.0            # the payload, J and friction the model lacks
    supervisor:
      handover_lead_s: 0.01                    # predictive: the blend is done before |M| climbs
