# rdvo_train: losses, MPI communicator, trainer, checkpoints, metrics log, checkpoint inspection.
# Targets of other folders are linked only when they exist, so the tree always configures.
file(GLOB RDVO_TRAIN_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
list(FILTER RDVO_TRAIN_SOURCES EXCLUDE REGEX ".*_test\\.cc$")
list(FILTER RDVO_TRAIN_SOURCES EXCLUDE REGEX ".*/(test_scene|bench_train|mpi_gtest_main)\\.cc$")

set(RDVO_TRAIN_DEPS "")
foreach(lib rdvo_model rdvo_pipeline rdvo_geometry rdvo_eval)
  if(TARGET ${lib})
    list(APPEND RDVO_TRAIN_DEPS ${lib})
  endif()
endforeach()

# The trainer needs model/; reading shards needs pipeline/. Until they exist, fewer sources build.
set(RDVO_TRAIN_FULL OFF)
if(TARGET rdvo_model)
  set(RDVO_TRAIN_FULL ON)
else()
  list(FILTER RDVO_TRAIN_SOURCES EXCLUDE REGEX ".*/(trainer|train_options|inspect|shard_source_stub)\\.cc$")
endif()
if(NOT TARGET rdvo_pipeline OR NOT TARGET rdvo_model)
  list(FILTER RDVO_TRAIN_SOURCES EXCLUDE REGEX ".*/shard_source\\.cc$")
endif()

add_library(rdvo_train STATIC ${RDVO_TRAIN_SOURCES})
rdvo_torch_target(rdvo_train)
target_link_libraries(rdvo_train PUBLIC ${RDVO_TRAIN_DEPS} rdvo_tensorboard MPI::MPI_C nlohmann_json::nlohmann_json)
# C API only: keep OpenMPI's deprecated C++ bindings (and their link deps) out of C++ includes of mpi.h.
target_compile_definitions(rdvo_train PUBLIC OMPI_SKIP_MPICXX=1 MPICH_SKIP_MPICXX=1)
if(TARGET rdvo_preprocess)
  target_link_libraries(rdvo_train PUBLIC rdvo_preprocess)
endif()
if(TARGET rdvo_eval)
  target_compile_definitions(rdvo_train PUBLIC RDVO_HAVE_EVAL=1)
endif()
if(TARGET rdvo_pipeline AND TARGET rdvo_model)
  target_compile_definitions(rdvo_train PUBLIC RDVO_HAVE_PIPELINE=1)
endif()

# Synthetic scene renderer shared by the training tests (exact depth and poses).
if(RDVO_TRAIN_FULL)
  add_library(rdvo_train_testing STATIC test_scene.cc)
  rdvo_torch_target(rdvo_train_testing)
  target_include_directories(rdvo_train_testing PUBLIC ${OpenCV_INCLUDE_DIRS})
  target_link_libraries(rdvo_train_testing PUBLIC rdvo_train ${OpenCV_LIBS})
endif()

# Single-process tests.
rdvo_add_test(train_comm_test SOURCES comm_test.cc TORCH LIBS rdvo_train LABELS train TIMEOUT 60)
rdvo_add_test(train_checkpoint_dir_test SOURCES checkpoint_dir_test.cc LIBS rdvo_train LABELS train TIMEOUT 60)

# MPI tests: main() from mpi_gtest_main.cc (MPI init, results from rank 0, any rank's failure fails),
# launched with mpirun -np 2.
function(rdvo_add_mpi_test name)
  cmake_parse_arguments(A "" "TIMEOUT;NP" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${A_SOURCES} ${CMAKE_SOURCE_DIR}/train/mpi_gtest_main.cc)
  target_link_libraries(${name} PRIVATE ${A_LIBS} GTest::gtest MPI::MPI_C)
  rdvo_torch_target(${name})
  if(NOT A_NP)
    set(A_NP 2)
  endif()
  rdvo_scaled_timeout(A_TIMEOUT ${A_TIMEOUT})
  add_test(NAME ${name} COMMAND ${MPIEXEC_EXECUTABLE} -np ${A_NP} --oversubscribe --bind-to none
    -x OMP_NUM_THREADS=1 $<TARGET_FILE:${name}>)
  set_tests_properties(${name} PROPERTIES TIMEOUT ${A_TIMEOUT} LABELS "train;mpi" SKIP_RETURN_CODE 77
    ENVIRONMENT "RDVO_SHARED_DATA=${CMAKE_SOURCE_DIR}/../shared/data;RDVO_BIN=${CMAKE_BINARY_DIR}/apps/rdvo;OMP_NUM_THREADS=1;OMPI_ALLOW_RUN_AS_ROOT=1;OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1;OMPI_MCA_rmaps_base_oversubscribe=1;${RDVO_TEST_SCALE_ENV}")
endfunction()

rdvo_add_mpi_test(train_comm_mpi_test SOURCES comm_mpi_test.cc LIBS rdvo_train TIMEOUT 60)

if(RDVO_TRAIN_FULL)
  rdvo_add_test(train_losses_test SOURCES losses_test.cc TORCH LIBS rdvo_train rdvo_train_testing
    LABELS train TIMEOUT 120)
  if(TARGET rdvo_eval)
    # rdvo's `official` / `paper` losses against train/official_loss_ref.py and train/paper_loss_ref.py.
    rdvo_add_test(train_losses_ref_test SOURCES losses_ref_test.cc TORCH LIBS rdvo_train rdvo_eval
      LABELS train TIMEOUT 300)
  endif()
  rdvo_add_test(train_augment_test SOURCES augment_test.cc TORCH LIBS rdvo_train rdvo_train_testing
    LABELS train TIMEOUT 120)
  rdvo_add_test(train_train_options_test SOURCES train_options_test.cc TORCH LIBS rdvo_train
    LABELS train TIMEOUT 60)
  rdvo_add_test(train_shard_source_test SOURCES shard_source_test.cc TORCH LIBS rdvo_train
    LABELS train TIMEOUT 60)
  rdvo_add_test(train_inspect_test SOURCES inspect_test.cc TORCH LIBS rdvo_train LABELS train TIMEOUT 120)
  rdvo_add_test(train_trainer_test SOURCES trainer_test.cc TORCH LIBS rdvo_train rdvo_train_testing
    LABELS train TIMEOUT 400)
  # Benchmark (not a test): bench/train.sh runs it under mpirun -np 1 and 2.
  add_executable(rdvo_train_bench bench_train.cc)
  rdvo_torch_target(rdvo_train_bench)
  target_link_libraries(rdvo_train_bench PRIVATE rdvo_train rdvo_train_testing)
  rdvo_add_mpi_test(train_trainer_mpi_test SOURCES trainer_mpi_test.cc
    LIBS rdvo_train rdvo_train_testing TIMEOUT 300)
endif()
