# train/ sources, relative to phonemenet/train/.
list(APPEND PHONEMENET_PIPELINE_SOURCES checkpoint.cpp trainer.cpp optimizer.cpp stages.cpp run_loader.cpp
     pretrain_encoder.cpp  # pretrain encoder: FastSpeech 2 on flite speech
     family.cpp  # the model-family registry and what every family's stages share
     family_phonemenet.cpp  # stages vqvae, phonemenet
     speech_family.cpp family_faceformer.cpp family_codetalker.cpp  # the speech-driven baselines
     distributed.cpp  # c10d data parallel (the only file that includes c10d)
     adam_kernel.cpp)  # the fused Adam loop (no LibTorch; -O3 -fno-math-errno so that it vectorises)
