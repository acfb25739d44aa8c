# The single `rdvo` binary. Subcommands are the cmd_*.cc files (each registers itself).
file(GLOB RDVO_CMD_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cmd_*.cc)
add_executable(rdvo main.cc common_flags.cc shared_flags.cc ${RDVO_CMD_SOURCES})
rdvo_torch_target(rdvo)
# The source dir (for bench/*.py) as a generated header, so no absolute path is on any compile line.
configure_file(${CMAKE_CURRENT_SOURCE_DIR}/source_dir.h.in ${CMAKE_BINARY_DIR}/generated/rdvo_source_dir.h @ONLY)
target_include_directories(rdvo PRIVATE ${CMAKE_BINARY_DIR}/generated)
# Every library folder exports its target; link whichever exist.
# rdvo_train_testing: the synthetic scene renderer, used by `rdvo bench train|gemm|scaling` for its windows.
foreach(lib rdvo_geometry rdvo_model rdvo_preprocess rdvo_pipeline rdvo_eval rdvo_infer rdvo_train rdvo_train_testing
    rdvo_plot)
  if(TARGET ${lib})
    target_link_libraries(rdvo PRIVATE ${lib})
  endif()
endforeach()
target_link_libraries(rdvo PRIVATE MPI::MPI_C)
set_target_properties(rdvo PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/apps)
