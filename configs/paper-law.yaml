# The paper's control law (Sec. IV-B): u = k (r_des - r_tip) + r_des_dot with k = 1/s, no integral
# action, no friction feedforward. msx's defaults add both (README, Control: 1.77 -> 0.05 mm with
# the ideal localizer). Use: msx servo --config configs/paper-law.yaml ... (make servo-eval does).
controller:
  gain_per_s: 1.0
  integral_gain_per_s2: 0.0
  friction_compensation: 0.0
