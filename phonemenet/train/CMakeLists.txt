# Library `phonemenet_pipeline`: the pipeline from a corpus to files: model families and their
# trainers and run loading (train/), inference (infer/), exporters (export/) and the benchmarks
# that time them (bench/).
# Sits above `phonemenet_datasets` (it needs the rig and CorpusDataset) and below
# `phonemenet_evaluation` (the evaluator runs inference). Each folder lists its own files.
set(PHONEMENET_PIPELINE_SOURCES)
include(sources.cmake)            # train/: stage 1 and stage 2 trainers, checkpoints, schedules
include(../infer/sources.cmake)   # infer/: text -> deltas, K samples
include(../export/sources.cmake)  # export/: OBJ/PLY/NPY/LLF CSV/WAV/glTF/MP4
include(../bench/sources.cmake)   # bench/: `bench`, `bench align`, `model summary`
phonemenet_add_library(phonemenet_pipeline pipeline "${PHONEMENET_PIPELINE_SOURCES}"
                       PUBLIC phonemenet phonemenet_datasets)
set_source_files_properties(adam_kernel.cpp PROPERTIES COMPILE_OPTIONS "-O3;-fno-math-errno" SKIP_PRECOMPILE_HEADERS ON)
# train/distributed.cpp: c10d Gloo always (Debian's and the official libtorch ship it), NCCL on request.
if(PHONEMENET_NCCL)
  target_compile_definitions(phonemenet_pipeline PRIVATE PHONEMENET_WITH_NCCL)
endif()
