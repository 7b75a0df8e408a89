"""Error-state layouts by name, one place per model.

Navigation errors are estimate minus truth: dr position (NED metres), dv velocity (NED), psi
attitude with C_b_n(est) = (I - [psi x]) C_b_n(true). Sensor states are what is left of each
sensor error after the current estimate is removed (truth minus estimate), so the feedback adds
them to the estimate: bg/ba gyro/accelerometer biases (body, SI), sg/sa scale-factor errors
(dimensionless).
"""


class Idx:
    DR = slice(0, 3); DV = slice(3, 6); PSI = slice(6, 9)
    BG = slice(9, 12); BA = slice(12, 15)
    SG = slice(15, 18); SA = slice(18, 21)


MODELS = {"simplified9": (0, 9), "psi9": (1, 9), "psi15": (2, 15), "psi21": (3, 21)}
