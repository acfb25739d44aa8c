# Cross-folder and end-to-end tests (CLI, MPI, faults). Unit tests live beside the code they test.
rdvo_add_test(cli_test SOURCES cli_test.cc LIBS rdvo_common)
