# The evaluator library (configuration, orchestration, results) and mdreg-eval.
add_library(mdreg_eval STATIC config.cpp register.cpp score.cpp evaluator.cpp results_io.cpp result_json.cpp
            result_rows.cpp)
target_include_directories(mdreg_eval PUBLIC ${CMAKE_SOURCE_DIR}/eval/include ${CMAKE_SOURCE_DIR}/eval/src)
target_include_directories(mdreg_eval SYSTEM PRIVATE ${HDF5_INCLUDE_DIRS})
target_link_libraries(mdreg_eval PUBLIC mdreg_core mdreg_features2d mdreg_features3d mdreg_fusion mdreg_measures
  PRIVATE TBB::tbb PkgConfig::TOMLPP ${HDF5_CXX_LIBRARIES} ${HDF5_LIBRARIES})

# One-thread OpenMP regions inline (omp_inline.cpp), linked into mdreg-eval, its threads bench and
# mdreg._core (python/CMakeLists.txt); linking the OBJECT library adds its object. An executable
# must put GOMP_parallel in its dynamic symbol table to interpose libgomp's; a shared module
# exports it by its visibility attribute.
add_library(mdreg_omp_inline OBJECT omp_inline.cpp)
set_target_properties(mdreg_omp_inline PROPERTIES POSITION_INDEPENDENT_CODE ON)
target_link_libraries(mdreg_omp_inline INTERFACE ${CMAKE_DL_LIBS})

add_executable(mdreg-eval eval_main.cpp register_cli.cpp)
target_link_libraries(mdreg-eval PRIVATE mdreg_eval mdreg_omp_inline CLI11::CLI11)
target_link_options(mdreg-eval PRIVATE "LINKER:--export-dynamic-symbol=GOMP_parallel")

# tools/bench/eval/threads.sh builds it: the 1 -> 2 thread speed-up in alternating pairs.
add_executable(mdreg-eval-threads-bench EXCLUDE_FROM_ALL threads_bench.cpp)
target_link_libraries(mdreg-eval-threads-bench PRIVATE mdreg_eval mdreg_omp_inline CLI11::CLI11)
target_link_options(mdreg-eval-threads-bench PRIVATE "LINKER:--export-dynamic-symbol=GOMP_parallel")
