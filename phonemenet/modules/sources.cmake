target_sources(phonemenet PRIVATE)
