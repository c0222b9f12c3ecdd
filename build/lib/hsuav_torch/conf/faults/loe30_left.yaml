# Left elevon keeps 70 % of its effectiveness from 5 s on (loss of effectiveness 30 %).
onset_time: 5.0
effectiveness: {left: 0.7}
