"""ArduPilot in the loop (``autopilot.type: ardupilot``): ArduPlane's SITL flies the JSBSim
aircraft through its JSON simulator interface, on the harness's sensor errors.

- ``sitl``: the process (found, started with the harness's parameters, stopped) and the JSON
  physics link (servo frames in, one JSON state line out, in lockstep).
- ``link``: the MAVLink side, on loopback: parameters, the mission, arming and mode, GPS_INPUT
  from the harness's receiver, and ArduPilot's own estimate read back (GLOBAL_POSITION_INT,
  ATTITUDE, EKF_STATUS_REPORT).
- ``mission``: a scenario's plan (takeoff, route, approach, land) as a MAVLink mission, and an
  aircraft's servo map (aircraft/<name>/harness.yaml ``ardupilot``).
- ``feed``: the simulated feed whose IMU epochs are ArduPilot's physics frames.

ArduPilot's code is not part of the harness: the binary is the user's (``./waf plane`` of
ArduPilot's public sources, board sitl), named by ``autopilot.ardupilot.binary`` or
``HARNESS_ARDUPILOT``.
"""
