# Rudder stuck where it is at 5 s.
onset_time: 5.0
stuck_surface: rudder
