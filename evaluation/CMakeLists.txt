# Library `phonemenet_evaluation`: metrics, region sets, evaluator, reports.
include(sources.cmake)  # sets PHONEMENET_EVALUATION_SOURCES
phonemenet_add_library(phonemenet_evaluation evaluation "${PHONEMENET_EVALUATION_SOURCES}"
                       PUBLIC phonemenet phonemenet_datasets phonemenet_pipeline)
