# phonemenet_add_bench(bench_NAME file.cpp) lines, one per benchmark program
