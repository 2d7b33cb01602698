# The command line: a static library (so tests can call run_cli in-process) and a
# thin executable. Links every library; nothing below depends on it.
add_library(phonemenet_cli STATIC
  cli.cpp
  commands_data.cpp
  commands_data_synth.cpp
  commands_inspect.cpp
  commands_prepare.cpp
  commands_text.cpp
  commands_model.cpp
  commands_train.cpp
  commands_evaluate.cpp
  commands_experiment.cpp
  commands_synthesize.cpp
  commands_stream.cpp
  commands_view.cpp
  commands_bench.cpp)
target_link_libraries(phonemenet_cli PUBLIC phonemenet phonemenet_datasets phonemenet_pipeline phonemenet_evaluation
                      phonemenet_view
                      PRIVATE CLI11::CLI11 OpenMeshCore)
add_dependencies(phonemenet_cli phonemenet_version_stamp)
phonemenet_warnings(phonemenet_cli)

add_executable(phonemenet_exe main.cpp)
set_target_properties(phonemenet_exe PROPERTIES OUTPUT_NAME phonemenet)
target_link_libraries(phonemenet_exe PRIVATE phonemenet_cli)
phonemenet_warnings(phonemenet_exe)
