# A 2 s 1 - cos moment pulse from 5 s: 3e5 N m in pitch (Cm ~ 3.3e-4 at Mach 15, ~1.6 deg of elevon)
# and 5e4 N m in roll and yaw.
moment_amplitude: [5.0e4, 3.0e5, 5.0e4]
moment_shape: gust
moment_start: 5.0
moment_length: 2.0
