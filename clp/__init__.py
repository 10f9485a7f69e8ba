"""Closed Loop Primitives (CLPs): learning, recognition and generation of actions.

Notation (the paper's):
    x, ẋ, ẍ   position, velocity, acceleration of the end effector (metres, seconds)
    g         goal position; the goal-centred state is z = [x − g, ẋ]      (eq. 6)
    f(z, W)   the learned forcing term, here an LWPR model                  (eq. 5)
    w_f       weighting factor exp(−∫h dt), which decays from 1 to 0       (eq. 7–9)
    rs        recognition signals, a softmax of negative cumulative errors (eq. 11–12)
    Υ         decision threshold on rs_top1 / rs_top2

The package is pure numpy math (numba for LWPR's inner loops); it never imports
the server, the simulator or the 3-D scene.
"""
