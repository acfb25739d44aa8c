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
rdvo_add_test(train_transport_test SOURCES transport_test.cc TORCH LIBS rdvo_train LABELS train TIMEOUT 60)

# MPI tests: main() from mpi_gtest_main.cc (MPI init, results from rank 0, any rank's failure fails),
# launched with mpirun -np 2.
# rdvo_mpi_test_entry(<name> TARGET <exe> [NP n] [TIMEOUT s] [MPIRUN_ARGS ...] [GTEST_FILTER f] [ENV VAR=v ...]
#                     [FIXTURES_SETUP f] [FIXTURES_REQUIRED f]): one ctest entry running <exe> under mpirun.
function(rdvo_mpi_test_entry name)
  cmake_parse_arguments(A "" "TARGET;TIMEOUT;NP;GTEST_FILTER;FIXTURES_SETUP;FIXTURES_REQUIRED" "MPIRUN_ARGS;ENV"
    ${ARGN})
  if(NOT A_NP)
    set(A_NP 2)
  endif()
  set(filter)
  if(A_GTEST_FILTER)
    set(filter --gtest_filter=${A_GTEST_FILTER})
  endif()
  rdvo_scaled_timeout(A_TIMEOUT ${A_TIMEOUT})
  add_test(NAME ${name} COMMAND ${MPIEXEC_EXECUTABLE} -np ${A_NP} --oversubscribe --bind-to none ${A_MPIRUN_ARGS}
    -x OMP_NUM_THREADS=1 $<TARGET_FILE:${A_TARGET}> ${filter})
  set_tests_properties(${name} PROPERTIES TIMEOUT ${A_TIMEOUT} LABELS "train;mpi" SKIP_RETURN_CODE 77
    ENVIRONMENT "RDVO_SHARED_DATA=${CMAKE_SOURCE_DIR}/../shared/data;RDVO_BIN=${CMAKE_BINARY_DIR}/apps/rdvo;OMP_NUM_THREADS=1;OMPI_ALLOW_RUN_AS_ROOT=1;OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1;OMPI_MCA_rmaps_base_oversubscribe=1;${RDVO_TEST_SCALE_ENV};${A_ENV}")
  foreach(kind SETUP REQUIRED)
    if(A_FIXTURES_${kind})
      set_tests_properties(${name} PROPERTIES FIXTURES_${kind} ${A_FIXTURES_${kind}})
    endif()
  endforeach()
endfunction()

# rdvo_add_mpi_test(<name> SOURCES ... LIBS ... [TIMEOUT s] [NP n] [GTEST_FILTER f]): the binary and its entry.
function(rdvo_add_mpi_test name)
  cmake_parse_arguments(A "" "TIMEOUT;NP;GTEST_FILTER" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${A_SOURCES} ${CMAKE_SOURCE_DIR}/train/mpi_gtest_main.cc)
  target_link_libraries(${name} PRIVATE ${A_LIBS} GTest::gtest MPI::MPI_C)
  rdvo_torch_target(${name})
  rdvo_mpi_test_entry(${name} TARGET ${name} TIMEOUT ${A_TIMEOUT} NP "${A_NP}" GTEST_FILTER "${A_GTEST_FILTER}")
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
  rdvo_add_mpi_test(train_trainer_mpi_test SOURCES trainer_mpi_test.cc transport_mpi_test.cc
    LIBS rdvo_train rdvo_train_testing TIMEOUT 300 GTEST_FILTER -MpiTransport.*)
  # Ranks on different machines (issue 17): the gradient case and MpiTransport.* (which asserts from
  # inside the ranks which transport carried the allreduce, train/transport.h) under the ob1 PML with
  # one transport each, so neither UCX nor libfabric is used. The shared-memory entry saves its
  # allreduced gradient; the TCP entries compare theirs with it (the fixture orders them).
  set(transport_cases TrainerMpi.GradientOf2RanksEquals1RankWith2Windows:MpiTransport.*)
  set(shm_gradient ${CMAKE_CURRENT_BINARY_DIR}/transport_shm_gradient.bin)
  rdvo_mpi_test_entry(train_trainer_mpi_shm_test TARGET train_trainer_mpi_test TIMEOUT 120
    MPIRUN_ARGS --mca pml ob1 --mca btl vader,self GTEST_FILTER ${transport_cases}
    ENV RDVO_TEST_EXPECT_TRANSPORT=shm RDVO_TEST_GRADIENT_OUT=${shm_gradient} FIXTURES_SETUP rdvo_shm_gradient)
  # TCP over loopback only: the path between ranks on different machines.
  rdvo_mpi_test_entry(train_trainer_mpi_tcp_test TARGET train_trainer_mpi_test TIMEOUT 120
    MPIRUN_ARGS --mca pml ob1 --mca btl tcp,self --mca btl_tcp_if_include 127.0.0.1/8 GTEST_FILTER ${transport_cases}
    ENV RDVO_TEST_EXPECT_TRANSPORT=tcp RDVO_TEST_EXPECT_TCP_SUBNET=127.0.0.1/8 RDVO_TEST_GRADIENT_REF=${shm_gradient}
    FIXTURES_REQUIRED rdvo_shm_gradient)
  # Each rank in its own network namespace, TCP over a veth pair the test makes (trainer_netns_test.cc:
  # how, and when it skips).
  rdvo_add_test(train_trainer_mpi_netns_test SOURCES trainer_netns_test.cc LABELS "train;mpi" TIMEOUT 300
    ENV RDVO_TRAINER_MPI_TEST=$<TARGET_FILE:train_trainer_mpi_test> RDVO_MPIRUN=${MPIEXEC_EXECUTABLE}
        RDVO_NETNS_AGENT=${CMAKE_CURRENT_SOURCE_DIR}/netns_launch_agent.sh RDVO_TEST_GRADIENT_REF=${shm_gradient}
        OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1)
  set_tests_properties(train_trainer_mpi_netns_test PROPERTIES FIXTURES_REQUIRED rdvo_shm_gradient)
endif()
