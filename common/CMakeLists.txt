# rdvo_files: crash-safe file output (temp name + fsync + rename) for every writer in rdvo. No torch.
# fault_hooks.h is header-only and comes with rdvo_common's include path.
add_library(rdvo_files STATIC atomic_file.cc)
target_include_directories(rdvo_files PUBLIC ${CMAKE_SOURCE_DIR})

rdvo_add_test(common_atomic_file_test SOURCES atomic_file_test.cc LIBS rdvo_files LABELS common TIMEOUT 60)
