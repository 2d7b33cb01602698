# The causal motion decoder (issue 28): frame t is decoded from the codes of frames <= t only, within a
# bounded look-back (model.vqvae.lookback frames per attention layer), so `phonemenet stream` hands each
# frame out as the generation loop makes it. Stage 1 differs (model.vqvae), so the experiment runner
# trains this method its own stage 1, in seed_S/causal/vqvae.
model:
  vqvae: {causal: true}
