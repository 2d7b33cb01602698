# train/ sources, relative to phonemenet/train/.
list(APPEND PHONEMENET_TRAIN_SOURCES checkpoint.cpp trainer.cpp stages.cpp train_run.cpp run_loader.cpp
     distributed.cpp)
