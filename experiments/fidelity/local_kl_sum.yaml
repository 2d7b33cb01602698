# Fidelity (issue 40): the local KL summed over chunks (the paper) instead of averaged. An overlay.
model:
  modulation: {local_kl: sum}
