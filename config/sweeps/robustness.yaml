# hydro sweep config/sweeps/robustness.yaml --out runs/sweep-robustness --workers 2
# The paper's pendulum from -16 deg on a box of plant uncertainty around the configured SIL
# plant. The servos keep the nominal model (config/rig.yaml, Table II): only the plant
# varies. 300 Latin-hypercube samples, each run once per servo (900 lockstep runs).
name: robustness
experiment: pendulum
theta0_deg: -16.0
duration_s: 10.0
servos: [proposed, conventional, proposed_i]
samples: 300
seed: 1
method: lhs
timeout_s: 120.0
record: false
parameters:
  plant_sim.hose_length_m: {uniform: [0.5, 4.0]}             # the paper: 1.9 m
  plant_sim.viscous_friction_ns_m: {loguniform: [20.0, 2000.0]}
  plant_sim.coulomb_friction_n: {uniform: [0.0, 100.0]}
  plant_sim.cap_bulk_modulus_pa: {uniform: [0.7e+8, 2.1e+8]}  # Table II 1.4e8 +-50 %
  plant_sim.rod_bulk_modulus_pa: {uniform: [0.6e+8, 1.8e+8]}  # Table II 1.2e8 +-50 %
  plant_sim.valve_flow_gain_scale: {uniform: [0.8, 1.6]}      # calibrated 1.19
  plant_sim.valve_natural_frequency_hz: {loguniform: [40.0, 400.0]}
  plant_sim.pressure_noise_pa: {uniform: [0.0, 2.0e+4]}
maps:
  - [plant_sim.hose_length_m, plant_sim.valve_flow_gain_scale]
  - [plant_sim.valve_natural_frequency_hz, plant_sim.cap_bulk_modulus_pa]
