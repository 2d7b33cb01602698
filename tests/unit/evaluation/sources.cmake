list(APPEND PHONEMENET_TEST_SOURCES unit/evaluation/test_metrics.cpp unit/evaluation/test_evaluator.cpp
     unit/evaluation/test_lipsync.cpp unit/evaluation/test_statistics.cpp
     unit/evaluation/test_experiment_table.cpp unit/evaluation/test_experiment_output.cpp
     unit/evaluation/test_evaluate_latent.cpp)
