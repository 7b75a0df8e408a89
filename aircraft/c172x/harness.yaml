# What the harness adds to JSBSim's bundled c172x (the JSBSim model itself comes from the jsbsim
# package; put a c172x.xml here to fly your own model instead).
#
# Lever arms from the CG, body axes (forward, right, down), metres. The IMU sits at the CG and
# the antenna on the cabin roof is not modelled yet: the GNSS model currently reports the CG, so
# both are zero until the sensor models apply lever arms.
imu_lever_arm_m: [0.0, 0.0, 0.0]
gnss_lever_arm_m: [0.0, 0.0, 0.0]
# Python-side autopilot gains (SI, radians; see harness/truth/aircraft.py for every key).
autopilot:
  roll_kp: 2.0
  roll_ki: 0.3
  roll_kd: 0.4
  pitch_kp: 3.0
  pitch_kd: 0.8
  pitch_ki: 0.5
  climb_kp: 0.08        # 0.03 left a 1.5 m, 10 s porpoise in holds; 0.08 damps it to 0.3 m
  climb_ki: 0.01
  alt_kp: 0.15
  heading_kp: 1.2
  max_bank_deg: 30.0
# clean stall, calibrated airspeed (the POH's 48 KCAS, flaps up); below 1.1x of it a run warns
stall_speed_kts: 48
# a whole flight's ends (truth/ground.py): the POH's speeds (KIAS ~ KCAS here), pitch and heights
ground:
  rotate_kts: 55
  climb_kts: 74
  approach_kts: 65
  circuit_kts: 85
  rotate_pitch_deg: 8
  climb_rate_mps: 3.0
  flare_height_m: 6
# ArduPilot in the loop (autopilot.type: ardupilot; harness/ardupilot): ArduPlane's outputs as
# JSBSim's controls, per output channel the linear map from its PWM range (us) to the properties'
# range; the brakes are set while the aircraft stands on its wheels with the throttle at idle.
# ardupilot.parm: ArduPlane's tuning for this aircraft, applied before a scenario's own file.
ardupilot:
  params: [ardupilot.parm]
  servos:
    - {channel: 1, properties: [fcs/aileron-cmd-norm], pwm: [1000, 2000], to: [-1, 1]}
    - {channel: 2, properties: [fcs/elevator-cmd-norm], pwm: [1000, 2000], to: [-1, 1]}
    - {channel: 3, properties: [fcs/throttle-cmd-norm], pwm: [1000, 2000], to: [0, 1]}
    - {channel: 4, properties: [fcs/rudder-cmd-norm], pwm: [1000, 2000], to: [-1, 1]}
    # the nose wheel turns the other way from the rudder's sign (JSBSim: positive steers right)
    - {channel: 4, properties: [fcs/steer-cmd-norm], pwm: [1000, 2000], to: [1, -1]}
  brakes: [fcs/left-brake-cmd-norm, fcs/right-brake-cmd-norm]
  # JSBSim's c172x ignores its nose wheel command: the rudder channel brakes the wheel on its side
  # instead (above 1500 us: left, as the reversed SERVO4 means)
  brake_steering: {channel: 4, gain: 0.6}
  throttle_channel: 3
  idle_pwm: 1050
