# walk2roll default robot: the prototype and controller of the paper
# ("walk2roll", ../shared/reference/walk2roll-paper.tex). Units are physical
# (degrees, seconds, hertz, volts, amperes); w2r-codegen converts them to the
# firmware's native units and reports every rounding.
#
# Sign conventions (paper, Section II.A): body angle theta_G about the lateral
# axis, 0 = upright, forward (clockwise) rolling makes theta_G decrease; leg
# "front" is the paper's "+" leg, "rear" the "-" leg; leg angle 0 = nominal
# (closed), positive = opening.
#
# Mapping to the authors' original sketches: their "front" leg (driver channel
# B) is the paper's rear leg and their "back" leg (channel A) is the paper's
# front leg; their state numbers differ too. This file uses the paper's names.

robot:
  name: walk2roll-prototype
  board: uno_wifi_rev2
  mass_kg: 0.373            # Section IV.A: total mass with batteries
  length_m: 0.11            # Section IV.A: 110 x 113 x 109 mm upright
  battery_v: 7.4            # two 3.7 V 18650 cells in series (Section IV.A)
  motor_stall_a: 0.55       # stall current per motor at plant.rated_v: no
                            # datasheet found (parameters: below); eq. (4)
                            # charges it at battery_v, the twin's power model
                            # scales it with the terminal voltage
  motors_per_leg: 2         # two gearmotors in parallel per leg (Section IV.A)
  masses_kg:                # Section IV.A, 3D-printed parts; the rest of mass_kg
    chassis: 0.062          # (motors, board, batteries: 193 g) is placed by the
    front_legs: 0.062       # physics twin so that the robot's CoM is
    rear_legs: 0.056        # geometry.com_mm (the paper set its CoM with the battery)

motor_driver:
  type: tb6612fng
  standby_pin: 6
  duty_limit: 0.59          # 150/255, the original controller's PWM clamp
  idle: brake               # brake (IN1 = IN2 = high) or coast when duty = 0

legs:
  front:                    # paper "+" leg; original sketch "back", channel A
    in1_pin: 5
    in2_pin: 4
    pwm_pin: 3
    enc_a_pin: 10
    enc_b_pin: 11
    counts_per_rev: 9818    # at 4x decoding; the original sketch reached about
                            # 1500 counts at the 55 degree stop (27.3 per degree)
    encoder_decoding: 2     # A's edges only: 13.6 counts/deg, plenty for the
                            # 2 deg tolerance, and half the interrupts of 4x
                            # (bench_avr_cycles: at top speed 4x costs ~12 % of
                            # the CPU in interrupts, 2x ~6 %)
    direction: 1            # +1: positive duty opens the leg
    range_deg: [-10, 45]    # Section IV.A: 55 degrees of travel about nominal
    tolerance_deg: 2.0      # "reached target" band for guards
  rear:                     # paper "-" leg; original sketch "front", channel B
    in1_pin: 7
    in2_pin: 8
    pwm_pin: 9
    enc_a_pin: 13
    enc_b_pin: 12
    counts_per_rev: 9818
    encoder_decoding: 2
    direction: 1
    range_deg: [-10, 45]
    tolerance_deg: 2.0

imu:
  chip: lsm6ds3             # LSM6DS3 or LSM6DS3TR-C on the board's SPI bus
  cs_pin: 30
  int_pin: 31
  odr_hz: 208               # legal LSM6DS3 codes only; the original ran 104 Hz
  accel_fs_g: 4
  gyro_fs_dps: 1000         # rolling peaks well above 500 deg/s
  timeout_s: 0.05           # no new sample for this long -> IMU fault
  mounting:                 # which IMU axis points forward / up in the body
    forward: +y
    up: +z
    pitch: +x               # body rate = +gyro_x (nose up = theta_G rising)
  position_mm: {y: 0, z: 0} # chip in the body frame of geometry; the paper gives
                            # no position: chosen at the body centre

estimator:
  # theta_G = atan2(a_forward, a_up) (Section IV.B), fused with the gyroscope
  # by a complementary filter so impacts do not flip the event controller.
  tau_s: 0.25
  rollback_rate_dps: 40     # body rate above this (backward) is a rollback

pid:
  # Gains in duty (fraction of full PWM) per degree of leg error; the
  # original's 0.03 / 0.02 / 0.001 V per count against 5 V are about these.
  # deadband_deg: within it of its target a leg is left idle (duty 0, the
  # driver's brake) with the integral held; 0 = off, the original's PID,
  # which had none. At most legs.*.tolerance_deg. Written here so a tuned
  # value has its place in tuned.yaml.
  front: {kp: 0.16, ki: 0.11, kd: 0.0055, output_limit: 0.59, integral_limit: 0.2, deadband_deg: 0}
  rear:  {kp: 0.16, ki: 0.11, kd: 0.0055, output_limit: 0.59, integral_limit: 0.2, deadband_deg: 0}

loops:
  inner_hz: 1000            # encoder PID; outer loop runs on every IMU sample

safety:
  stall_s: 0.5              # duty saturated and encoder still this long -> fault
  # Effort with no motion below the clamp: a dead encoder the PID pushes
  # against just under saturation (issue 13: the rear duty sat at 0.569 for
  # 9 s). Holding a reached target needs well under this (kp 0.16/deg: 0.35
  # is ~1 deg of error plus the whole integral), so only a blocked leg or a
  # dead encoder stays above it for a second.
  stall_effort: 0.35
  stall_effort_s: 1.0

homing:
  # The encoders count from wherever the legs were at reset: a leg powered up
  # open would be driven into its stop by the first target. Homing pushes both
  # legs gently against a hard stop at start-up (and on `w2r-host send home`);
  # walk / roll are refused until it has finished. Toward the OPEN stops:
  # closing both legs to -10 deg brings the feet under the body and the
  # standing robot tips over forward (the twin fell in 0.3 s, after which it
  # could not walk); opening widens the stance, and S1 / A then close the legs.
  duty: 0.3                 # 77/255 toward the stop: well above the gearbox
                            # friction, well below the PID's 0.59 clamp (a soft
                            # landing on the stop); our choice
  direction: open           # toward range_deg[1]
  still_s: 0.15             # encoder still this long against the stop = there
  timeout_s: 3.0            # 55 deg of travel at this duty takes under 0.5 s
  at_start: true
  stop_deg: {front: 45, rear: 45}     # the open stops (legs.*.range_deg[1])

telemetry:
  baud: 115200
  rate_hz: 100
  # Counters for the person watching (no guard reads them); w2r-codegen warns
  # about any other counter that is incremented but never read (a typo).
  counters: [rolls, recoveries, steps]

# The HIL's model of each leg's gearmotors (w2r-hil only; the firmware never
# sees it). Per motor, at the output shaft, quoted at rated_v; unset keys take
# the defaults documented in hil/device.py (PLANT_DEFAULTS). Where each value
# comes from, or the interval it may lie in: parameters: at the end.
plant:
  rated_v: 6.0
  stall_torque_nm: 0.35
  no_load_rpm: 60
  gear_ratio: 350
  rotor_inertia_kgm2: 9.0e-9
  viscous_nms: 1.0e-3
  friction_nm: 0.02
  leg_inertia_kgm2: 3.0e-5
  stop_stiffness_nm_per_rad: 100
  stop_damping_nms: 1.0

# The twin's contact and sensor figures that belong to the robot (w2r-hil
# only; defaults in hil/twin/mjcf.py). `w2r-hil run --friction` overrides
# floor_friction for one run.
twin:
  floor_friction: 0.5
  contact_timeconst_s: 0.005
  contact_dampratio: 1.0
  imu_tilt_deg: 0
  # The board's sensing and supply (issue 25, item 6; parameters: below has
  # each one's source or interval). Offsets nominal 0: their sign is unknown,
  # the ensembles draw them.
  imu_accel_bias_g: 0
  imu_gyro_bias_dps: 0
  imu_accel_delay_periods: 1.0
  imu_gyro_delay_periods: 1.0
  gear_backlash_deg: 1.5
  battery_internal_ohm: 0.25

modes:
  initial: stop             # the robot holds still until the host asks
  stop_state: STOP          # a stop request from any state goes here at once

# Named guard constants (units: those of the signal each is compared with);
# the reasons for the values are beside the guards that use them. theta_S1 =
# -180 would leave the S3 -> S1 guard its fallback alone (theta_G never reads
# below -180): the paper's first version.
constants:
  t_S1_rest: 1.0            # s: S1 at rest this long -> R1 kick (start-up)
  theta_S2: -30             # deg: S1 -> S2, front leg starts opening
  theta_S3: -75             # deg: S2 -> S3, both legs open
  theta_S1: -155            # deg: S3 -> S1, closing as the body passes -pi

# What may vary at run time (firmware parameters, set over the link; see
# w2r-design tune), and in what range. Ranges: thresholds within the rolling
# quadrant they belong to, targets within the legs' travel, gains within a
# factor of about 3 of the defaults. S1's targets may go past nominal to the
# -10 deg stop (as R4's rear does); kd down to 0, the original sketches'
# derivative (docs/twin.md: kd's one-count kicks are most of the holding
# duty); output_limit not below safety.stall_effort 0.35, which must stay
# under it (a lower value makes an invalid spec, not a gait); deadband_deg
# up to 1.9, one encoder count (0.07 deg) inside the 2 deg tolerance, so a
# leg pushed out of its band is driven back before it stops counting as
# reached (holding within the tolerance was ~19 % of a tuned roll's eq. (4)
# energy, docs/design-analysis.md).
tunables:
  t_S1_rest: [0.3, 2.0]
  theta_S2: [-60, -10]
  theta_S3: [-150, -60]
  theta_S1: [-180, -120]
  gaits.roll.states.S1.targets.front: [-10, 45]
  gaits.roll.states.S1.targets.rear: [-10, 45]
  gaits.roll.states.S2.targets.front: [0, 45]
  gaits.roll.states.S2.targets.rear: [0, 45]
  gaits.roll.states.S3.targets.front: [0, 45]
  gaits.roll.states.S3.targets.rear: [0, 45]
  gaits.roll.states.R1.targets.rear: [5, 45]
  pid.front.kp: [0.05, 0.5]
  pid.rear.kp: [0.05, 0.5]
  pid.front.ki: [0, 0.3]
  pid.rear.ki: [0, 0.3]
  pid.front.kd: [0, 0.02]
  pid.rear.kd: [0, 0.02]
  pid.front.output_limit: [0.36, 0.59]
  pid.rear.output_limit: [0.36, 0.59]
  pid.front.integral_limit: [0, 0.2]
  pid.rear.integral_limit: [0, 0.2]
  pid.front.deadband_deg: [0, 1.9]
  pid.rear.deadband_deg: [0, 1.9]

gaits:
  stop:
    upright: STOP
    states:
      STOP:
        targets: {front: hold, rear: hold}
        transitions:
          - {to: A,  when: "mode == walk"}
          - {to: S1, when: "mode == roll"}

  roll:
    # Section III.B and the control diagram: S1 closed, S2 front partly open,
    # S3 both open, S1 again past -pi; R1 / R2 recovery (the paper's), R3 / R4
    # (ours) for a robot lying on its back.
    upright: S1
    states:
      S1:
        targets: {front: 0, rear: 0}
        transitions:
          - {to: A,  when: "mode == walk and theta_G > -15 and theta_G < 15 and abs(omega_G) < 20"}
          - {to: R1, when: "rolling_back and theta_G < -20 and theta_G > -120"}
          - {to: R1, when: "t_state > t_S1_rest and theta_G > -60 and theta_G < 30 and abs(omega_G) < 15"}
          - {to: S2, when: "theta_G < theta_S2 and theta_G > -120"}
          # On its back (ours; the paper's R1 / R2 do not cover it): closed
          # legs make a well at theta_G ~ +130 between barriers at ~+95 and
          # ~+160 (CoM only ~2 mm below either), where a robot that lost its
          # momentum past -pi (a weak motor, a step) rocks or lies for good.
          # Only once it rests there: R3's push is backward, so fired while
          # the body still rolled back (the first version also took
          # rolling_back) it sent the robot back over its top (over an 8 mm
          # step, 3 of 8 noise seeds retreated 0.7 m; docs/twin.md).
          - {to: R3, when: "theta_G > 60 and theta_G < 150 and t_state > t_S1_rest and abs(omega_G) < 15"}
      S2:
        targets: {front: 25, rear: 0}
        transitions:
          - {to: S1, when: "rolling_back"}
          # -75, not the first version's -90: the legs need about 0.2 s to
          # open fully (262 deg/s at the duty clamp and 7.4 V) and the
          # estimate lags by ~10 deg here, so at -90 they were still half
          # closed when the body passed -pi at 500-600 deg/s (twin).
          - {to: S3, when: "theta_G < theta_S3"}
      S3:
        targets: {front: 45, rear: 45}
        entry: [{inc: rolls}]
        transitions:
          # Close "once the robot orientation passes -pi" (III.B). The guard
          # reads the estimator, which lags the body by 15-25 deg at rolling
          # speed (centripetal acceleration pulls the accelerometer term; the
          # physics twin, docs/twin.md): theta_G < -155 fires with the body at
          # about -175..-185. Closing 30 deg past -pi (the first version's
          # "theta_G > 0 and theta_G < 150", still the fallback) costs the
          # robot its momentum: closed legs lift the CoM ~14 mm upside down,
          # and it rocked back every revolution in the twin.
          - {to: S1, when: "theta_G < theta_S1 or (theta_G > 0 and theta_G < 150)"}
          - {to: S1, when: "rolling_back and theta_G > -150 and theta_G < 0"}
          - {to: R2, when: "t_state > 0.8 and theta_G < -120 and abs(omega_G) < 20"}
      R1:
        # rear-leg kick to restart forward rolling (original: 700 counts, 0.5 s)
        targets: {front: 0, rear: 26}
        entry: [{inc: recoveries}]
        transitions:
          - {to: S1, when: "t_state > 0.5"}
      R2:
        # front retracts, rear stays open; back to S3 while still near -pi
        targets: {front: 0, rear: 45}
        entry: [{inc: recoveries}]
        transitions:
          - {to: S3, when: "t_state > 0.3 and (theta_G < -150 or theta_G > 170)"}
          - {to: S1, when: "t_state > 0.3"}
      R3:
        # On its back the robot rests on the rear leg alone. Opening it
        # pushes the body backward (the joint's reaction) up toward the
        # +160 barrier: the run-up for R4. 12 deg: enough to climb there,
        # not so much that the body rolls back over -pi (20 deg did, twin).
        targets: {front: 0, rear: 12}
        entry: [{inc: recoveries}]
        transitions:
          - {to: R4, when: "abs(theta_G) > 140 or t_state > 0.5"}
      R4:
        # The rear leg closes past nominal: the reaction swings the body
        # forward, over the barrier at ~+95, which is lowest with the rear
        # leg at its -10 stop (0.7 mm above the well instead of 2.2 mm at
        # 0 deg; CoM height along the outline, as w2r-design computes r_GP);
        # -8 stays 2 deg off the stop. The robot rolls off its back.
        targets: {front: 0, rear: -8}
        transitions:
          - {to: S1, when: "theta_G < 60 and theta_G > -60"}
          - {to: S1, when: "t_state > 1.0"}

  walk:
    # Section III.C: inchworm gait, about 1 s per cycle. The first version
    # (B: rear to 22, C: front to 15) walked backward in the physics twin:
    # with the rear leg still 22 deg open in C the front foot carries most of
    # the load and anchors, so A's opening pushes the body back. Closing the
    # rear fully in B puts its foot under the body; the front then retracts
    # to 22 deg (the original sketches' 600 counts) and A's opening throws
    # the front foot forward. A's dwell of 0.5 s gives the paper's ~1 s cycle.
    upright: A
    states:
      A:
        targets: {front: 45, rear: 45}
        entry: [{inc: steps}]
        transitions:
          - {to: S1, when: "mode == roll and front_reached and rear_reached"}
          - {to: B,  when: "mode == walk and t_state > 0.5 and front_reached and rear_reached"}
      B:
        targets: {front: 45, rear: 0}       # rear closes: its foot comes under the body
        transitions:
          - {to: C, when: "rear_reached or t_state > 0.4"}
      C:
        targets: {front: 22, rear: 0}       # front partly retracts: the rear foot anchors
        transitions:
          - {to: A, when: "front_reached or t_state > 0.4"}

geometry:
  # Leg-shape analysis (w2r-design; paper Sections II.A-B and III.A, Fig.
  # "leg-profile"). Body frame: origin at the body box centre, y forward, z up,
  # millimetres. The rear leg is the front leg mirrored (y -> -y).
  body_mm: {width: 60, height: 60}   # Section II.B: nominal 60 x 60 mm body
  # CoM (y_G, z_G): the paper gives no numbers, only "modestly off center"
  # (II.B) and "forward-shifted" (III.C), and one figure: the legs keep at
  # least 50 mm from the CoM (Fig. "leg-profile"). Chosen: 4 mm forward, and
  # 3 mm up, the height at which that minimum distance is largest (50.8 mm;
  # the first version's 10 mm up gave 46 mm). Under eqs. (2)-(3) a CoM shift
  # adds a pure sinusoid to r_GP, so J1, J2 and the proposed states do not
  # depend on it; it only moves the barriers. The physics twin is sensitive
  # to the height (docs/twin.md): at 10 mm up it never rolled continuously.
  com_mm: {y: 4, z: 3}
  # Joints at (+-y_L, z_L): motors "mounted in pairs on top of the chassis"
  # (IV.A); the numbers are ours: 12 mm either side of centre, 18 mm up.
  joint_mm: {y: 12, z: 18}
  resolution_deg: 15                 # III.B: accelerometer resolution +-15 deg
  leg:
    # r(phi) keypoints [phi_deg, r_mm]: phi measured at the joint from the
    # forward axis, counter-clockwise positive, leg closed. Derived from Fig.
    # "leg-profile": the upper part (phi >= 68) is the 70 mm circle centred
    # between the shafts seen from the joint after opening 45 deg, so fully
    # open legs form that circle over the top; the tip (105.5 deg) meets the
    # mirrored leg on the centreline when closed; below, the radius grows
    # steadily to the foot ("gradually increasing radius from the upper to
    # lower part", II.B). Result: at least 35 mm from the shaft (paper: 32),
    # at least 50.8 mm from the CoM (paper: 50), 110.6 x 113.1 mm closed (paper:
    # 110 x 113 upright stance). The lower-part radii are our choice.
    tip: free                        # not Algorithm 1's flat tip: the prototype was "adjusted"
    keypoints:
      - [-95.0, 70.0]                # F: foot, near the bottom centre
      - [-76.9, 63.5]
      - [-58.8, 57.4]
      - [-40.6, 51.8]
      - [-22.5, 46.7]
      - [-4.4, 42.2]                 # forward-most region (length 110.6 mm)
      - [13.8, 38.4]
      - [31.9, 35.5]
      - [68.5, 38.0]                 # from here on: the 70 mm open circle
      - [87.0, 41.9]
      - [105.5, 44.9]                # A: tip on the centreline, top 61 mm

# Where every physical value above comes from (w2r.codegen.parameters;
# `w2r-hil params` prints the table). source: a paper section, a datasheet
# or a measurement; estimate: the interval the value may lie in, with its
# basis; fitted: the result the value was chosen to make come out. The
# ensembles (`w2r-hil run --physics --ensemble N`) draw every estimate from
# its interval; docs/twin.md gives the bands and each estimate's sensitivity.
parameters:
  robot.mass_kg: {source: "paper IV.A: total robot mass 373 g with microcontroller, motors and batteries"}
  robot.masses_kg.chassis: {source: "paper IV.A: empty chassis 62 g (3D-printed ABS)"}
  robot.masses_kg.front_legs: {source: "paper IV.A: front legs 62 g"}
  robot.masses_kg.rear_legs: {source: "paper IV.A: rear legs 56 g"}
  robot.battery_v:
    estimate: [6.8, 8.4]
    basis: "paper IV.A: two 3.7 V 18650 cells in series, 7.4 V nominal; a 2S Li-ion pack reads 8.4 V full and about 6.8 V near empty under load. The open-circuit voltage: the motor supply sags below it with the current (twin.battery_internal_ohm)"
  robot.motor_stall_a:
    estimate: [0.4, 0.8]
    basis: "no FIT0487 datasheet found (the value was labelled 'datasheet' without one); 0.55 A at 6 V is the earlier spec's figure. The interval covers it and the same winding's 0.68 A at 7.4 V (stall current scales with voltage), which eq. (4) would charge at battery_v"
  robot.motors_per_leg: {source: "paper IV.A: four gearmotors, mounted in pairs, two acting on each leg"}
  geometry.body_mm.width: {source: "paper II.B: nominal 60 x 60 mm body"}
  geometry.body_mm.height: {source: "paper II.B: nominal 60 x 60 mm body"}
  geometry.com_mm.y:
    estimate: [0, 8]
    basis: "the paper gives no number: 'modestly off center' (II.B), 'forward-shifted' (III.C); 4 mm chosen"
  geometry.com_mm.z:
    estimate: [0, 10]
    basis: "the paper gives no number; 10 mm up was the first version, 3 mm up is where the legs' least clearance from the CoM is largest (50.8 mm; paper Fig. leg-profile: 50 mm)"
    fitted: "moved 10 -> 3 mm in the change that made the twin roll and walk forward; default gait, rolling speed against it: 0 mm 0.310 m/s, 3 mm 0.272, 6 mm 0.043 with 6 recoveries, 10 mm -0.013 (issue 25, 1 ms step; docs/twin.md, Sensitivity, has today's ends)"
  geometry.joint_mm.y:
    estimate: [11, 13]
    basis: "ours ('mounted in pairs on top of the chassis', IV.A); 12 mm makes the closed tips meet on the centreline (Fig. leg-profile); +-1 mm for the print"
  geometry.joint_mm.z:
    estimate: [16, 20]
    basis: "ours: the shafts on top of the chassis, 18 mm up; +-2 mm for the motor mounts"
  geometry.leg: {source: "derived from paper Fig. leg-profile (70 mm open circle, 110 x 113 mm upright stance); the lower-part radii are ours (see geometry.leg)"}
  legs.front.range_deg: {source: "paper IV.A: 55 degrees of travel; the split about nominal (-10 / +45) is ours"}
  legs.rear.range_deg: {source: "paper IV.A: 55 degrees of travel; the split about nominal (-10 / +45) is ours"}
  legs.front.counts_per_rev: {source: "the original controller sketches: about 1500 counts (4x) at the 55 degree stop"}
  legs.rear.counts_per_rev: {source: "the original controller sketches: about 1500 counts (4x) at the 55 degree stop"}
  imu.position_mm.y:
    estimate: [-15, 15]
    basis: "the paper gives none; the LSM6DS3 is on the Uno WiFi Rev2 board inside the body, placed at the centre here"
  imu.position_mm.z:
    estimate: [-15, 15]
    basis: "the paper gives none; board inside the 60 mm body box"
  plant.rated_v: {source: "FIT0487 listing 'Geared motor w/Encoder 6V 41RPM 380:1' (DFRobot product 1437, as a public parts list quotes it; no datasheet found)"}
  plant.stall_torque_nm:
    estimate: [0.2, 0.35]
    basis: "no FIT0487 figure found; 0.35 N m is the HIL plant's earlier default, above the ~0.245 N m (2.5 kg cm) gearbox makers give as the instantaneous limit of 380:1 micro metal gearboxes; the lower end is a motor that stalls near that limit"
  plant.no_load_rpm:
    estimate: [41, 60]
    basis: "41 rpm at 6 V is the FIT0487 listing's rating (no datasheet found); 60 rpm is the HIL plant's earlier default, kept as the nominal so the figures stay comparable"
  plant.gear_ratio:
    estimate: [350, 380]
    basis: "380:1 in the FIT0487 listing; 350.6 from the original sketches' 9818 counts per output turn with a 7-pulse encoder at 4x. Only the reflected rotor inertia depends on it"
  plant.rotor_inertia_kgm2:
    estimate: [4.0e-9, 2.5e-8]
    basis: "no figure for the FIT0487's motor (12 mm N20 can); catalogue rotor inertias of 10-12 mm DC motors are about 0.04-0.25 g cm^2. x ratio^2 x 2 motors it is the hinge armature (2.2e-3 kg m^2 nominal, ~14x the leg's own inertia), which sets how fast the legs respond"
  plant.viscous_nms:
    estimate: [0, 3.0e-3]
    basis: "ours: gearbox viscous loss; no figure found"
  plant.friction_nm:
    estimate: [0.01, 0.05]
    basis: "ours: gearbox Coulomb friction, 3-14 % of the stall torque (small gearmotors break away at a few tenths of a volt to about 1 V of 6 V)"
  plant.leg_inertia_kgm2:
    estimate: [1.5e-5, 6.0e-5]
    basis: "replay plant only (the twin uses the leg bodies): a ~30 g leg 25-45 mm from its hinge"
  plant.stop_stiffness_nm_per_rad:
    estimate: [50, 200]
    basis: "replay plant only: about 0.3 deg into a stop at full drive"
  plant.stop_damping_nms:
    estimate: [0.5, 2.0]
    basis: "replay plant only: about critical for the stop spring"
  twin.floor_friction:
    estimate: [0.3, 0.6]
    basis: "dry ABS on a wood floor (the paper's first surface, V.E); typical dry plastic-on-wood figures. The paper's failure surface (foam mat) is about 0.7"
  twin.contact_timeconst_s:
    estimate: [0.003, 0.008]
    basis: "ours: a printed ABS leg on wood barely rebounds; at least 2 physics steps (MuJoCo's rule), a few ms"
  twin.contact_dampratio:
    estimate: [0.7, 1.0]
    basis: "ours: near critical (no bouncing at touchdown was observed, paper V, Walking)"
  twin.imu_tilt_deg:
    estimate: [-1.5, 1.5]
    basis: "ours: the board's mounting in the body (screws in printed holes) and the chip's on the board; the accelerometer's zero-g offset, which the first version folded in here (+-2.5 deg), is twin.imu_accel_bias_g now"
  twin.imu_accel_bias_g:
    estimate: [-0.04, 0.04]
    basis: "LSM6DS3 datasheet (DocID026899 Rev 8, February 2016), Table 3 mechanical characteristics: linear acceleration zero-g level offset LA_TyOff +-40 mg typical, on the forward axis that theta_G's atan2 reads (about +-2.3 deg of tilt); the firmware does not calibrate it. Nominal 0: the sign is a chip's own"
  twin.imu_gyro_bias_dps:
    estimate: [-10, 10]
    basis: "LSM6DS3 datasheet (DocID026899 Rev 8, February 2016), Table 3: angular rate zero-rate level G_TyOff +-10 dps typical (the LSM6DS3TR-C's is lower), on the pitch axis the estimator integrates; the firmware does not calibrate it, so with tau_s 0.25 it offsets theta_G by up to ~2.5 deg. Nominal 0: the sign is a chip's own"
  twin.imu_accel_delay_periods:
    estimate: [0.5, 2.0]
    basis: "the LSM6DS3 datasheet (DocID026899 Rev 8) gives the accelerometer chain (analog anti-aliasing filter, its bandwidth set by the ODR, then the digital output stage) but no group delay; ours: half to two output periods at imu.odr_hz (2.4-9.6 ms at 208 Hz), what a ~ODR/2 anti-aliasing filter and the sample-and-hold of one output period give; the twin makes the chain a first-order low-pass with this time constant (its group delay at the body's few Hz), so a one-step contact impulse is integrated, not point-sampled. Nominal one period"
  twin.imu_gyro_delay_periods:
    estimate: [0.5, 2.0]
    basis: "the LSM6DS3 datasheet (DocID026899 Rev 8) gives the gyroscope's digital low-pass chain, its cut-off set by the ODR, but no group delay; ours: half to two output periods (2.4-9.6 ms at 208 Hz), as for the accelerometer, and the same first-order low-pass in the twin. Nominal one period"
  twin.gear_backlash_deg:
    estimate: [0.5, 3.0]
    basis: "no figure for the FIT0487's 380:1 gearbox; ours: micro metal spur gearboxes of this size (five or six stages of 0.3-module spur gears) have about 1-3 deg of play at the output shaft. The encoder is on the motor shaft, so the firmware never sees the play"
  twin.battery_internal_ohm:
    estimate: [0.1, 0.5]
    basis: "ours (the paper gives none): two 18650 Li-ion cells in series at 30-100 mOhm DC resistance each when fresh (more cold or worn), plus holder springs, switch and wires 50-200 mOhm. At the four motors' stall (~2.2-2.7 A at 7.4 V) the supply sags 0.2-1.4 V"
