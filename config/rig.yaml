# hydro rig parameters, ROS 2 params format (valid for `--ros-args --params-file`).
# SI units, in the key names. Every value says where it comes from:
#   [T2]      Table II of the paper        [paper]  the paper's text
#   [assumed] chosen here; the reason follows   [calibrated] fitted so that the SIL plant's
#   identified uncertainty factor matches Table II (see README, "Plant model").
# `hydro params check config/rig.yaml` validates this file; every node validates it at start.

/**:
  ros__parameters:
    # --- nominal cylinder (what was identified on the rig) ---------------------------
    cap_stroke_m: 0.038            # [T2] L+
    rod_stroke_m: 0.038            # [T2] L-
    cap_area_m2: 7.0e-4            # [T2] A+
    rod_area_m2: 5.4e-4            # [T2] A-
    cap_pipe_volume_m3: 5.9e-5     # [T2] V+min
    rod_pipe_volume_m3: 5.9e-5     # [T2] V-min
    cap_bulk_modulus_pa: 1.4e+8     # [T2] b+ (effective, rubber hose)
    rod_bulk_modulus_pa: 1.2e+8     # [T2] b-
    cap_flow_gain: 2.8e-4          # [T2] Cc+, used as m^2/(s sqrt(Pa)) (docs/theory.md sec. 1)
    rod_flow_gain: 2.7e-4          # [T2] Cc-
    supply_pressure_pa: 7.0e+6      # [T2] P
    flow_gain_reading: eq3         # [assumed] Cc+ on the supply edges, Cc- on the tank edges,
                                   #   as eq. (3) is printed; 'table2' = per chamber side
    u1_s: 2.7e-3                   # [T2] uncertainty factor, pole 1/u1 = 370 rad/s
    u2: 2.9e-2                     # [T2]
    u3: 1.3                        # [T2]
    pendulum_mass_kg: 0.21         # [T2] m2
    pendulum_com_m: 0.5            # [T2] l2
    pendulum_inertia_kgm2: 1.8e-4  # [T2] I2, taken about the pendulum's centre of mass
    # --- shared by the valve side and the servo --------------------------------------
    rate_hz: 1000.0                # [assumed] node rate (the paper does not give its loop rate)
    tr_s: 0.005                    # [assumed] Tr = 5 ms (servo and balancer model): the force
                                   #   error on a moving piston is Tr k(s) ds/dt (README)
    spool_limit_m: 1.0e-3          # [assumed] +-1 mm spool travel: with Cc of Table II this is
                                   #   ~30 l/min at 3.5 MPa drop, a typical servo valve size

    # --- CANopen node ids (the CAN driver and the emulated rig) ---------------------------
    valve_node_id: 1               # [assumed] servo valve, CiA 408
    pressure_node_id: 2            # [assumed] pressure transmitters, CiA 404
    position_node_id: 3            # [assumed] position sensors, CiA 404
    master_node_id: 100            # [assumed] the CAN driver's heartbeat

    # --- safety, for whichever node drives the valve (plant_sim or can_driver) --------
    safe_spool_m: 0.0              # [assumed] centred spool blocks both ports
    latch_file: ""                 # a latched safe state survives a restart in this file ("":
                                   #   in memory only; `hydro launch rig` on the real rig
                                   #   keeps it in ~/.local/state/hydro/can_driver.latch)
    command_timeout_s: 0.005       # [assumed] 5 missed ticks at 1 kHz -> safe state

    # --- mechanism (the paper: "given exactly in [20]", not in this paper) ----------
    piston_mass_kg: 0.5                 # [assumed] piston and rod
    link_length_m: 1.0                  # [assumed] l1: catching from -16 deg takes ~25 deg of joint
                                        #   travel at 1.0 m, ~30 at 0.6 m and ~60 at 0.3 m (README)
    link_com_m: 0.5                     # [assumed] lc1 (uniform link)
    link_mass_kg: 1.0                   # [assumed] m1 (aluminium tube)
    link_inertia_kgm2: 0.333            # [assumed] I1 about the joint axis (m1 l1^2 / 3)
    lever_base_m: 0.08                  # [assumed] lo1
    lever_link_m: 0.08                  # [assumed] lo2
    lever_angle_rad: 1.5707963267948966 # [assumed] 90 deg at phi = 0: lever arm 57 mm, +-34 deg travel
    gravity_m_s2: 9.81

plant_sim:
  ros__parameters:
    # valve
    valve_natural_frequency_hz: 150.0   # [assumed] two-stage servo valve, 90 deg phase at ~150 Hz
    valve_damping_ratio: 0.7            # [assumed]
    valve_flow_gain_scale: 1.19         # [calibrated] true/nominal flow gain -> u3 (README)
    valve_null_leakage_m3_s: 1.2e-5     # [assumed] 0.7 l/min at 7 MPa, datasheet-typical null leakage
    orifice_transition_pa: 1.0e+5        # [assumed] laminar below 0.1 MPa drop
    # hoses: bore follows from V-min (Table II) and the length: 6.3 mm
    hose_length_m: 1.9                  # [paper] non-short hydraulic pipes, 1.9 m
    hose_segments: 8                    # [assumed] lumped segments per hose (>= 4x the first mode)
    oil_density_kg_m3: 870.0            # [assumed] ISO VG 32 mineral oil
    oil_viscosity_pa_s: 0.028           # [assumed] ISO VG 32 at 40 C
    hose_unsteady_friction_scale: 9.0   # [calibrated] unsteady/steady wall friction -> u1 (README)
    hose_unsteady_time_constant_s: 0.0116  # [assumed] r^2/(26.4 nu): slowest term of Trikha's
                                        #   approximation of Zielke's unsteady friction
    # cylinder
    viscous_friction_ns_m: 200.0        # [assumed]
    coulomb_friction_n: 20.0            # [assumed] seal friction of a small cylinder
    coulomb_velocity_m_s: 1.0e-3        # [assumed] smoothing of the Coulomb term
    end_stop_stiffness_n_m: 1.0e+7       # [assumed]
    end_stop_damping_ns_m: 1.0e+4        # [assumed]
    joint_damping_nms_rad: 0.01         # [assumed]
    pendulum_damping_nms_rad: 1.0e-4    # [assumed]
    # sensors (assumed at the cylinder ports)
    pressure_noise_pa: 2000.0           # [assumed] 0.02 % of a 10 MPa sensor
    pressure_resolution_pa: 153.0       # [assumed] 16 bit over 10 MPa
    position_resolution_m: 1.0e-6       # [assumed] 1 um piston position sensor
    encoder_resolution_rad: 3.835e-4    # [assumed] 14-bit encoders (2 pi / 16384)
    spool_noise_m: 1.0e-6               # [assumed] spool LVDT noise
    seed: 1
    # integration, initial state, safety
    substeps: 10                        # [assumed] 100 us RK4 steps: same results as 50 us (README)
    initial_cap_pressure_pa: 2.9e+6      # [paper] p+(0) of the pendulum experiment
    initial_rod_pressure_pa: 3.7e+6      # [paper] p-(0)
    rt_priority: 30                     # [assumed] SCHED_FIFO on real-time transports: the
                                        #   sensor-to-valve chain (plant, servo) first
    cpu_wakeup_latency_us: 0            # [assumed] idle CPUs poll, not halt, while the node
                                        #   runs: its tick wakes on time (docs/realtime.md)

force_servo:
  ros__parameters:
    servo: proposed                # 'proposed' (2DOF, eq. 10), 'conventional' (eq. 15) or
                                   #   'proposed_i' (eq. 10 with integral action, docs/theory.md)
    kp_1_s: 30.0                   # [assumed] Kp, identical for both servos; <= 30 keeps the
                                   #   1 kHz closed loop within 1 % of 1/(Tr s + 1) (README)
    ki_1_s2: 300.0                 # [assumed] proposed_i: Ki = 10 Kp, integral corner 1.6 Hz
    td_s: 0.002                    # [assumed] Td = 2 samples: the conventional pseudo-derivative
    prewarp_hz: 70.0               # [assumed] Tustin prewarping: minimises the F_F error to 100 Hz
    gf_guard_pa: 1.0e+5            # [assumed] g_f uses pressure drops of at least 0.1 MPa
    input_timeout_s: 0.005         # [assumed] 5 ms without a complete sample set -> stop
    enable_after_s: 0.0            # experiments set 0.1 s (the paper: control from t = 0.1 s)
    rt_priority: 30                # [assumed] in the sensor-to-valve chain (see plant_sim)
    cpu_wakeup_latency_us: 0       # [assumed] as plant_sim

balancer:
  ros__parameters:
    law: lqr                       # 'paper' (F^d = K_theta theta), 'paper_pd', or 'lqr'
    k_theta_n_deg: 2.0             # [assumed] paper law gain (README: sweep)
    k_theta_dot_n_s_deg: 0.2       # [assumed] paper_pd damping gain
    lqr_q: [3000.0, 100000.0, 1.0, 1.0, 0.0]  # [assumed] phi, theta, rates, F: keeps the catch
                                   #   within ~18 deg of the -34 deg joint stop (README)
    lqr_r: 1.0e-4                  # [assumed] weight on F^d [N]
    force_limit_n: 5000.0          # [assumed] |F^d| limit (a reference, not the force; A+ P = 4.9 kN)
    angle_limit_deg: 30.0          # [assumed] give up beyond 30 deg
    velocity_cutoff_hz: 5.0        # [assumed] rate estimates from 14-bit encoders (README)
    output_cutoff_hz: 60.0         # [assumed] F^d low-pass: without it the proposed servo's
                                   #   feedforward (HF gain 5300) turns encoder steps into
                                   #   +-0.5 mm spool chatter; 30 Hz leaves a delay margin of
                                   #   1 sample, 60 Hz of 3 (`hydro delay-margin`, README)
    reference_delay_samples: 0     # experiments only: F^d published this many samples late
    rt_priority: 30                # [assumed] as the sensor-to-valve chain: at 20 (or normal
                                   #   priority) beside three SCHED_FIFO 30 processes on two
                                   #   cores it starves and F^d goes stale (emulated rig under
                                   #   rclpy: 1013 of 10 000 samples, not balanced)
    cpu_wakeup_latency_us: 0       # [assumed] as plant_sim

force_step:
  ros__parameters:
    force_initial_n: 0.0
    force_step_n: 500.0            # [paper] Fig. 8: step to 500 N
    step_time_s: 0.1               # [paper] control starts at t = 0.1 s

experiment:
  ros__parameters:
    mode: spool                    # 'spool' (open loop, replaces the servo) or 'force' (F^d)
    excitation: chirp              # 'chirp', 'steps' or 'prbs'
    spool_amplitude_m: 5.0e-6      # [assumed] ~0.8 kN of C_f at 1 Hz with a locked piston
    force_amplitude_n: 100.0       # [assumed] force mode
    start_s: 0.5                   # settle this long before the excitation
    excitation_s: 40.0             # [assumed] 40 s: 1 Hz to 50 Hz, coherence >= 0.95 in 1-20 Hz
    f_start_hz: 1.0
    f_stop_hz: 50.0
    step_dwell_s: 0.5
    prbs_bit_s: 0.002
    seed: 1
    hold_gain_1_s: 20.0            # [assumed] weak hold on C_f (pole at ~3 Hz); 0: pure open loop
    gf_guard_pa: 1.0e+5
    envelope_min_pressure_pa: 0.5e+6   # [assumed] abort outside 0.5-6.5 MPa (P = 7 MPa)
    envelope_max_pressure_pa: 6.5e+6
    envelope_stroke_m: 0.030       # [assumed] 8 mm short of either end stop (L+- = 38 mm)
    envelope_duration_s: 120.0     # [assumed] abort a run that goes on longer than this

viewer:
  ros__parameters:
    host: 127.0.0.1                # [assumed] loopback: open it to the LAN deliberately
    port: 8765                     # Foxglove's default WebSocket port
    max_rate_hz: 0.0               # every message (set e.g. 50 for a slow link)
    derived: true                  # serve /view/driving_force, /view/casimir, /view/force_error
    nice_increment: 10             # lower priority than every control node

recorder:
  ros__parameters:
    bag_path: ""                   # set per run (hydro sets it to OUT/bag)
    split_period_s: 1.0            # [assumed] one MCAP file a second: a kill loses at most 1 s
    chunk_size_bytes: 65536        # [assumed] small chunks
    on_recorder_failure: stop      # a failed bag write (disk full, I/O error): stop = ERROR on
                                   # /diagnostics and the e-stop latched; warn = ERROR only
    min_free_mb: 100.0             # [assumed] refused at start below it; a failure (as above)
                                   #   once the free space holds less than 4 split periods more

can_driver:
  ros__parameters:
    can_interface: socketcan       # [assumed] the rig PC: SocketCAN on can0 at 1 Mbit/s
    can_channel: can0
    can_bitrate: 1000000
    valve_eds: ""                  # "": config/canopen/valve_cia408.eds; a vendor's EDS here
    pressure_eds: ""               # "": config/canopen/pressure_cia404.eds
    position_eds: ""               # "": config/canopen/position_cia404.eds
    pdo_period_s: 0.001            # [assumed] every device's TPDO each 1 ms cycle
    setpoint_timeout_s: 0.005      # [assumed] the valve's own setpoint deadline: 5 missed
                                   #   cycles -> its fault reaction, whatever the PC does
    heartbeat_period_s: 0.01       # [assumed] heartbeats every 10 ms, the driver's and the devices'
    heartbeat_timeout_s: 0.05      # [assumed] 5 missed heartbeats -> that node is lost
    valve_fault_reaction: disabled # [assumed] the valve's fault reaction: its fail-safe spool
    valve_control_mode: 2          # CiA 408: spool position, closed loop
    valve_extra_sdo: []            # a vendor valve's own objects, e.g. ["0x2830:0=1"]
    sensor_timeout_s: 0.003        # [assumed] 3 missed PDOs at 1 kHz -> device silent, valve safe
    reconnect_period_s: 0.5
    rx_thread: true                # [assumed] a sample is published as its last PDO arrives
    arm_on_start: false            # the valve stays disabled until `hydro arm` (/rig/arm)
    arm_on_exposed_network: false  # DDS open beyond loopback without SROS2: arming refused
    operator_heartbeat_timeout_s: 0.0  # dead-man on /rig/operator_heartbeat (0: none)
    arm_pressure_window_pa: [1.0e+5, 7.5e+6]  # [assumed] arming needs both port pressures in
                                   #   here: pressure on the lines, no sensor at full scale
    # what the sensors read beside the truth and the valve's null: `hydro calibrate` measures
    # them on the rig and writes them as an overlay (--params config/rig.yaml --params FILE)
    cap_pressure_offset_pa: 0.0    # [calibrate] p+ reading at zero gauge (pump off)
    rod_pressure_offset_pa: 0.0    # [calibrate] p- reading at zero gauge
    piston_offset_m: 0.0           # [calibrate] piston reading in the pinned pose
    joint_offset_rad: 0.0          # [calibrate] joint encoder reading in the pinned pose
    pendulum_offset_rad: 0.0       # [calibrate] pendulum encoder reading upright in its jig
    valve_null_m: 0.0              # [calibrate] spool setpoint of zero flow (pump on, pinned)
    rt_priority: 30                # [assumed] in the sensor-to-valve chain
    cpu_wakeup_latency_us: 0       # [assumed] as plant_sim

rig_emulator:
  ros__parameters:
    can_interface: virtual         # overridden per run: virtual (lockstep) or socketcand (hub)
    can_channel: vcan0
    jitter_us: 0.0                 # [assumed] real-time runs set 50 us of send jitter
    rt_priority: 30                # [assumed] it stands in for the rig's hardware
    cpu_wakeup_latency_us: 0       # [assumed] as plant_sim

calibrate:
  ros__parameters:
    step: sensors                  # 'sensors' (pump off) or 'null' (pump on); `hydro calibrate STEP`
    settle_s: 0.5                  # [assumed] let the readings settle first
    average_s: 2.0                 # [assumed] 2000 samples: a 2 kPa noise averages to ~50 Pa
    reference_piston_m: 0.0        # the pinned pose: mid-stroke at phi = 0 (the lever's geometry)
    reference_joint_rad: 0.0
    reference_pendulum_rad: 0.0    # upright in its jig
    max_pressure_offset_pa: 2.0e+5  # [assumed] 2 % of a 10 MPa transmitter
    max_pressure_noise_pa: 2.0e+4  # [assumed] 10x the transmitters' noise: more is a running pump
    max_piston_offset_m: 2.0e-3    # [assumed]
    max_angle_offset_deg: 5.0      # [assumed] an encoder mounted more than 5 deg off is a fault
    max_angle_noise_deg: 0.2       # [assumed] at rest: a few counts of a 14-bit encoder
    max_piston_noise_m: 5.0e-5     # [assumed]
    null_sweep_m: 5.0e-5           # [assumed] +-5 % of the spool travel, slowly: ports blocked
    null_sweep_s: 4.0              # [assumed] one way of the sweep
    max_valve_null_m: 1.0e-4       # [assumed] 10 % of the travel: beyond it the valve needs service
    arm_timeout_s: 2.0
