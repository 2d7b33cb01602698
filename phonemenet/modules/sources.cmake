target_sources(phonemenet PRIVATE modules/text_encoder.cpp modules/duration_adapter.cpp modules/weights.cpp
               modules/functional.cpp modules/transformer.cpp modules/vqvae.cpp modules/aligner.cpp
               modules/modulation.cpp modules/phonemenet.cpp)
# Audio-driven baselines (issue 15): audio front ends, FaceFormer, CodeTalker stage 2, wav2vec 2.0.
target_sources(phonemenet PRIVATE modules/audio_frontend.cpp modules/faceformer.cpp modules/codetalker.cpp
               modules/wav2vec2.cpp)
# Issue 29: FastSpeech 2 as TTS, for pretraining the phoneme encoder.
target_sources(phonemenet PRIVATE modules/fastspeech2.cpp)
