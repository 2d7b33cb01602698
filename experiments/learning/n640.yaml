# Scale `n640` of experiments/learning_curve.yaml: the `small` sizes on 640 training sentences per
# subject, at the curve's fixed step budget (about 5,460 stage-1 and 2,730 stage-2 steps: 2 and 1
# epochs of the 640-sentence corpus; batch 1, about 2731 chunks per epoch here: 2 and 1 epochs).
base: ../scales/small.yaml
train:
  vqvae: {epochs: 2, val_every: 1}
  phonemenet: {epochs: 1, val_every: 1}
data:
  # 28 of the 3,200 takes say the name "Lou", which flite's text normalisation reads as "Louisiana"
  # (a state abbreviation), so their TextGrid words disagree with their transcripts and the corpus
  # reader refuses them; they are skipped and counted (data prepare lists them) until the G2P keeps
  # lexicon words as written.
  skip_invalid: true
