target_sources(phonemenet PRIVATE modules/text_encoder.cpp modules/duration_adapter.cpp modules/weights.cpp
               modules/functional.cpp modules/transformer.cpp modules/vqvae.cpp modules/aligner.cpp
               modules/modulation.cpp modules/phonemenet.cpp modules/wav2vec2.cpp)
