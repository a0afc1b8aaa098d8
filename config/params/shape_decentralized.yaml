# Finger gains of the decentralized shape scenario (one finger_controller node per finger),
# read after shape_control.yaml. 36 controller nodes answer each state 10–50 ms later than one
# node does (p99 under load, spikes beyond), and the default gains (kp 60, kd 3, ki 150,
# rho/epsilon 25 N/m) tolerate about 24 ms of loop delay: beyond it the fingers ring (4.5 % of
# R at 28 ms). These put the loop's crossover near 10 rad/s for the 0.2 kg fingers, which keeps
# it stable up to about 80 ms of delay (`pliant experiment SCENARIO --command-delay S` measures
# it): slower to converge (about 6.3 s to 1 % of the initial error instead of 1.6 s), same goal.
/**:
  ros__parameters:
    kp: 6.0          # N/m
    kd: 0.9          # N·s/m
    ki: 15.0         # N/(m·s)
    rho: 0.02        # N, robust term
    epsilon: 0.005   # m, boundary layer (rho / epsilon = 4 N/m near the goal)
