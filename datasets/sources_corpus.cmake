# loaders: Sample, corpus loaders (one file per job), chunking, splits, cache, inspect, torch::data integration.
list(APPEND PHONEMENET_DATASETS_SOURCES
  corpus_files.cpp       # folder listing, corpus.yaml, vertex files
  corpus_index.cpp       # the files of every utterance, per layout
  corpus_alignment.cpp   # TextGrid -> words/phones/durations, transcripts, resampling
  corpus_chunking.cpp    # chunks of <= max_frames at word boundaries
  corpus_splits.cpp      # split names, seeded assignment, split files
  corpus_load.cpp        # one utterance (with capture repairs), build_corpus
  corpus_summary.cpp     # JSON/text summaries
  inspect.cpp            # `data inspect`: files, rigs, corpora
  corpus_audio.cpp       # the speech of every chunk (audio-driven baselines)
  cache.cpp torch_dataset.cpp)
