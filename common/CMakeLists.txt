# rdvo_files: output that fails safely, no torch: crash-safe files (temp name + fsync + rename) for
# every writer in rdvo, and progress lines that never block (progress_line.h). fault_hooks.h is
# header-only and comes with this include path.
add_library(rdvo_files STATIC atomic_file.cc progress_line.cc)
target_include_directories(rdvo_files PUBLIC ${CMAKE_SOURCE_DIR})

rdvo_add_test(common_atomic_file_test SOURCES atomic_file_test.cc LIBS rdvo_files LABELS common TIMEOUT 60)
rdvo_add_test(common_progress_line_test SOURCES progress_line_test.cc LIBS rdvo_files LABELS common TIMEOUT 60)
