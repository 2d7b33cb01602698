# train/ sources, relative to phonemenet/train/.
list(APPEND PHONEMENET_TRAIN_SOURCES checkpoint.cpp trainer.cpp stages.cpp train_run.cpp run_loader.cpp
     baseline_run.cpp  # audio-driven baselines: FaceFormer / CodeTalker stages, runs
     distributed.cpp  # c10d data parallel (the only file that includes c10d)
     adam_kernel.cpp)  # the fused Adam loop (no LibTorch; -O3 -fno-math-errno so that it vectorises)
