include(formats/codec_sources.cmake)  # PHONEMENET_CODEC_SOURCES: every fuzzed codec
target_sources(phonemenet PRIVATE ${PHONEMENET_CODEC_SOURCES})
# formats-audio: speech input (any libsndfile container, mono, libsamplerate to 16 kHz, normalised).
target_sources(phonemenet PRIVATE formats/audio_input.cpp)
