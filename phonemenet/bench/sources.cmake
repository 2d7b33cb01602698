# bench/ sources (in phonemenet_pipeline: they time its trainers, inference and aligner), relative to
# phonemenet/train/.
list(APPEND PHONEMENET_PIPELINE_SOURCES
     ../bench/bench.cpp  # cost models and measurements (bench, model summary)
     ../bench/bench_align.cpp)  # bench align: the forced aligner's accuracy
