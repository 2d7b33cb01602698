# config/: YAML sections -> options structs of each module family (one converter each).
target_sources(phonemenet PRIVATE config/experiment.cpp config/model_config.cpp config/train_config.cpp
               config/baseline_config.cpp)  # audio-driven baselines
