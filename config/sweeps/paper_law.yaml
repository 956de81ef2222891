# hydro sweep config/sweeps/paper_law.yaml --out runs/sweep-paper-law --workers 2
# The paper's own balancer law F^d = K_theta theta (balancer.law: paper) with the proposed
# servo, over what the paper leaves open: the link's length and mass, the joint's damping,
# and K_theta. A uniform link (uniform_link: true): its centre of mass at l1/2 and its
# inertia m1 l1^2 / 3 follow the drawn length and mass. "Balanced" asks for 20 s.
name: paper_law
experiment: pendulum
theta0_deg: -16.0
duration_s: 20.0
servos: [proposed]
samples: 240
seed: 2
method: lhs
uniform_link: true
fixed:
  balancer: {law: paper}
parameters:
  plant_sim.link_length_m: {uniform: [0.2, 1.5], nominal: 1.0}
  plant_sim.link_mass_kg: {loguniform: [0.1, 3.0], nominal: 1.0}
  plant_sim.joint_damping_nms_rad: {loguniform: [0.001, 20.0], nominal: 0.01}
  balancer.k_theta_n_deg: {loguniform: [0.2, 200.0], nominal: 2.0}
maps:
  - [plant_sim.link_length_m, balancer.k_theta_n_deg]
  - [plant_sim.joint_damping_nms_rad, balancer.k_theta_n_deg]
