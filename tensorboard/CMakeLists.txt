# rdvo_tensorboard: TensorBoard event files (event.proto, rdvo's own subset of TensorBoard's messages,
# compiled by protoc at build time; CRC-32C from ISA-L; PNG images through OpenCV). No torch.
find_package(Protobuf REQUIRED)

add_library(rdvo_tensorboard STATIC crc32c.cc event_writer.cc event.proto)
# Generated as <build>/tensorboard/event.pb.{h,cc}: included as "tensorboard/event.pb.h".
protobuf_generate(TARGET rdvo_tensorboard LANGUAGE cpp
  PROTOC_OUT_DIR ${CMAKE_BINARY_DIR}/tensorboard)
target_include_directories(rdvo_tensorboard PUBLIC ${CMAKE_BINARY_DIR} ${OpenCV_INCLUDE_DIRS})
target_link_libraries(rdvo_tensorboard PUBLIC rdvo_common protobuf::libprotobuf-lite PkgConfig::ISAL
  opencv_core opencv_imgcodecs)

# The writer: CRC-32C known answers, record framing, a failing file (warned once, never thrown).
rdvo_add_test(tensorboard_event_writer_test SOURCES event_writer_test.cc LIBS rdvo_tensorboard
  LABELS "train;tensorboard" TIMEOUT 60)

# A real `rdvo train` run under mpirun -np 2 read back by tb_reader.py (python3-protobuf, descriptors and
# CRC-32C of its own): every scalar against metrics.jsonl, the depth previews, corrupt copies refused,
# a resumed run's SessionLog START, --notensorboard.
rdvo_add_test(tensorboard_test SOURCES tensorboard_test.cc LIBS rdvo_common LABELS "train;tensorboard;mpi"
  TIMEOUT 300)
