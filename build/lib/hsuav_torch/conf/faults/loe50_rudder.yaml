# Rudder keeps 50 % of its effectiveness from 5 s on.
onset_time: 5.0
effectiveness: {rudder: 0.5}
