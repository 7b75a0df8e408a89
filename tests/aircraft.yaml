# Every JSBSim aircraft with engines (jsbsim 1.3.3) on the default flight's first 120 s with an ideal
# IMU and a free INS: the ones that fly with their closure (the largest 3D position error, m, as
# measured; tests/test_whole_flight.py holds each under 3x it), and the ones refused in one line
# with the words their refusal says. The README's aircraft list is generated from this table
# (`make readme`): one table for both.
flies:
  "737": 4.28e-05
  "787-8": 4.49e-05
  "A320": 4.24e-05
  "A4": 3.58e-05
  "B747": 5.66e-05
  "Boeing314": 1.63e-05
  "c172p": 5.83e-05
  "c172r": 4.19e-05
  "c172x": 6.38e-05
  "c182": 4.78e-05
  "c310": 3.69e-05
  "Camel": 2.75e-05
  "DHC6": 4.72e-05
  "f16": 3.09e-04
  "F4N": 5.97e-06
  "F80C": 1.19e-05
  "global5000": 3.69e-05
  "J3Cub": 4.13e-05
  "MD11": 1.11e-04
  "OV10": 1.92e-05
  "pa28": 1.04e-04
  "T37": 5.35e-05
  "T38": 8.64e-06
  "t6texan2": 3.92e-05
refused:
  does not trim in level flight: [ah1s, C130, f22, J246, L410, p51d, paraglider, pc7, pogo-jsbsim, Short_S23, Submarine_Scout, wrightFlyer1903, X15, x24b, ZLT-NT]
  hit the ground: [B17, Concorde, f15, XB-70]
  a model written for FlightGear: [dr1, f104, fokker100, fokker50, L17, Pterosaur]
