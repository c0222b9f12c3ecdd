# Right elevon deflects 1 deg more (trailing edge up) than measured, from 5 s on.
onset_time: 5.0
bias_deg: {right: 1.0}
