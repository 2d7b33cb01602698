# Fidelity (issue 40): the paper's posterior q(z | V', H, f_ID) at training (the latent encoders see the
# ground-truth motion), the N(0, I) prior at test. An overlay.
model:
  modulation: {posterior: motion}
