# Deep network (hsuav_torch/approximators/deep.py, Deep) in every step: two hidden tanh layers of 8 units, every
# layer's weights adapted (Patil, Le, Greene & Dixon, IEEE Control Systems Letters 6, 2022, sigma-modified): the
# output layer by its regressor, the inner layers by the network's Jacobian transposed times z. gamma_w / sigma_w:
# the output layer; gamma_v / sigma_v: both inner layers. Gains as the MLP's. Its own keys, under params (left
# out: their defaults),
#   init_gain   float > 0, slope of the inner units' initial pre-activations   default 1.0
#   init_bias   float >= 0, spread of their initial biases                      default 1.5
# e.g. '+approximator.loop3.params.init_bias=1'. A bad value fails at start-up naming the key.
name: deep
loop1: {kind: deep, hidden: 8, gamma_w: 1.0, gamma_v: 0.1, sigma_w: 0.01, sigma_v: 0.01, c0: 0.5}
loop2: {kind: deep, hidden: 8, gamma_w: 10.0, gamma_v: 1.0, sigma_w: 0.01, sigma_v: 0.01, c0: 0.5}
loop3: {kind: deep, hidden: 8, gamma_w: 10.0, gamma_v: 1.0, sigma_w: 0.01, sigma_v: 0.01, c0: 2.0}
