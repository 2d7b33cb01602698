# Sources of phonemenet_evaluation (relative to evaluation/).
set(PHONEMENET_EVALUATION_SOURCES
  metrics.cpp     # MVE, LVE, FDD, MEE, CE, Diversity; accumulators
  metric_table.cpp  # the metric table: names, units, directions, pooling, where each is reported
  lipsync.cpp     # bilabial closure, opening correlation, lag, rounding
  statistics.cpp  # bootstrap intervals, paired comparison, spread over seeds
  methods.cpp     # test sequences, vertex space, zero / phoneme_mean / external methods, GT export
  evaluator.cpp   # the evaluate() loop: utterance by utterance, every method scored
  evaluation_report.cpp  # evaluate's reports: table.md/csv, results.json, plots, the CLI summary
  evaluation_view.cpp    # evaluate's OUT/view/ (rig .glb, each method's ARKit weights, phones, speech)
  run_method.cpp  # a trained PhonemeNet run as a Method (`evaluate --run DIR`)
  experiment_table.cpp   # the table over seeds: mean ± std, intervals, paired comparisons
  experiment_figures.cpp # Figures 7 and 8: every method side by side (MP4, contact sheet, a phone's grid)
  experiment_output.cpp  # the folders evaluate / experiment run write (markers), evaluation inputs
  experiment_spec.cpp    # `experiment run`: the spec and the configs it layers
  experiment_runner.cpp  # `experiment run`: plan, calibrate, train, evaluate per seed
  experiment_report.cpp) # `experiment run`: the table over seeds, results.json, the figures
