# phonemenet_add_bench(bench_NAME file.cpp) lines, one per benchmark program
phonemenet_add_bench(bench_text bench_text.cpp)
phonemenet_add_bench(bench_encoder bench_encoder.cpp)
phonemenet_add_bench(bench_dataset bench_dataset.cpp)
phonemenet_add_bench(bench_rig bench_rig.cpp)
phonemenet_add_bench(bench_metrics bench_metrics.cpp)
phonemenet_add_bench(bench_wav2vec2 bench_wav2vec2.cpp)
