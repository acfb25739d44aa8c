#!/usr/bin/python3
"""An independent reader of TensorBoard event files, for rdvo's tests (tensorboard/tensorboard_test.cc).

It shares nothing with rdvo's C++ writer: the record framing and the masked CRC-32C are checked here
with a CRC written from the definition (reflected polynomial 0x82F63B78), and the payloads are parsed
by python3-protobuf with message classes built at run time from descriptors written below, with
TensorBoard's field numbers (tensorflow/core/util/event.proto, tensorflow/core/framework/summary.proto)
-- not from rdvo's event.proto.

usage: tb_reader.py EVENT_FILE
Prints one JSON object: file_version, records, scalars [{step, tag, value, wall_time}], images
[{step, tag, height, width, colorspace, png_width, png_height}], session_starts [step]. A broken file
(bad length or payload CRC, a cut-short record, a payload that does not parse, no file_version record
first) is one line "FILE: record N at byte B: cause" on stderr and exit status 1.
"""
import json
import struct
import sys

from google.protobuf import descriptor_pb2, message_factory

F = descriptor_pb2.FieldDescriptorProto


def _crc_table():
    table = []
    for n in range(256):
        c = n
        for _ in range(8):
            c = (c >> 1) ^ 0x82F63B78 if c & 1 else c >> 1
        table.append(c)
    return table


_TABLE = _crc_table()


def crc32c(data):
    c = 0xFFFFFFFF
    for b in data:
        c = _TABLE[(c ^ b) & 0xFF] ^ (c >> 8)
    return c ^ 0xFFFFFFFF


def masked(crc):
    return (((crc >> 15) | (crc << 17)) + 0xA282EAD8) & 0xFFFFFFFF


def _field(msg, name, number, ftype, label=F.LABEL_OPTIONAL, type_name=None, oneof=None):
    f = msg.field.add(name=name, number=number, type=ftype, label=label)
    if type_name:
        f.type_name = type_name
    if oneof is not None:
        f.oneof_index = oneof


def event_class():
    fd = descriptor_pb2.FileDescriptorProto(name="tb_reader_event.proto", package="tbreader", syntax="proto3")
    summary = fd.message_type.add(name="Summary")
    image = summary.nested_type.add(name="Image")
    _field(image, "height", 1, F.TYPE_INT32)
    _field(image, "width", 2, F.TYPE_INT32)
    _field(image, "colorspace", 3, F.TYPE_INT32)
    _field(image, "encoded_image_string", 4, F.TYPE_BYTES)
    value = summary.nested_type.add(name="Value")
    value.oneof_decl.add(name="value")
    _field(value, "node_name", 7, F.TYPE_STRING)
    _field(value, "tag", 1, F.TYPE_STRING)
    _field(value, "simple_value", 2, F.TYPE_FLOAT, oneof=0)
    _field(value, "obsolete_old_style_histogram", 3, F.TYPE_BYTES, oneof=0)
    _field(value, "image", 4, F.TYPE_MESSAGE, type_name=".tbreader.Summary.Image", oneof=0)
    _field(summary, "value", 1, F.TYPE_MESSAGE, F.LABEL_REPEATED, ".tbreader.Summary.Value")
    session_log = fd.message_type.add(name="SessionLog")
    status = session_log.enum_type.add(name="SessionStatus")
    for name, number in (("STATUS_UNSPECIFIED", 0), ("START", 1), ("STOP", 2), ("CHECKPOINT", 3)):
        status.value.add(name=name, number=number)
    _field(session_log, "status", 1, F.TYPE_ENUM, type_name=".tbreader.SessionLog.SessionStatus")
    _field(session_log, "checkpoint_path", 2, F.TYPE_STRING)
    _field(session_log, "msg", 3, F.TYPE_STRING)
    event = fd.message_type.add(name="Event")
    event.oneof_decl.add(name="what")
    _field(event, "wall_time", 1, F.TYPE_DOUBLE)
    _field(event, "step", 2, F.TYPE_INT64)
    _field(event, "file_version", 3, F.TYPE_STRING, oneof=0)
    _field(event, "graph_def", 4, F.TYPE_BYTES, oneof=0)
    _field(event, "summary", 5, F.TYPE_MESSAGE, type_name=".tbreader.Summary", oneof=0)
    _field(event, "session_log", 7, F.TYPE_MESSAGE, type_name=".tbreader.SessionLog", oneof=0)
    return message_factory.GetMessages([fd])["tbreader.Event"]


class BadFile(Exception):
    pass


def png_size(data):
    if data[:8] != b"\x89PNG\r\n\x1a\n" or data[12:16] != b"IHDR":
        raise BadFile("image is not a PNG")
    return struct.unpack(">II", data[16:24])


def read_records(data):
    """Yields (index, offset, payload) of every record, checking the framing and both CRCs."""
    at, index = 0, 0
    while at < len(data):
        where = "record %d at byte %d" % (index, at)
        if len(data) - at < 12:
            raise BadFile(where + ": cut short in its header")
        header = data[at:at + 8]
        (length,) = struct.unpack("<Q", header)
        (length_crc,) = struct.unpack("<I", data[at + 8:at + 12])
        if length_crc != masked(crc32c(header)):
            raise BadFile(where + ": length CRC mismatch (stored %08x, computed %08x)"
                          % (length_crc, masked(crc32c(header))))
        if len(data) - at - 12 < length + 4:
            raise BadFile(where + ": cut short (%d payload bytes announced)" % length)
        payload = data[at + 12:at + 12 + length]
        (payload_crc,) = struct.unpack("<I", data[at + 12 + length:at + 16 + length])
        if payload_crc != masked(crc32c(payload)):
            raise BadFile(where + ": payload CRC mismatch (stored %08x, computed %08x)"
                          % (payload_crc, masked(crc32c(payload))))
        yield index, at, payload
        at += 16 + length
        index += 1


def read(path):
    assert crc32c(b"123456789") == 0xE3069283  # the reader's own known answer
    Event = event_class()
    with open(path, "rb") as f:
        data = f.read()
    out = {"file_version": None, "records": 0, "scalars": [], "images": [], "session_starts": []}
    for index, at, payload in read_records(data):
        e = Event()
        try:
            e.ParseFromString(payload)
        except Exception as err:  # DecodeError
            raise BadFile("record %d at byte %d: payload does not parse: %s" % (index, at, err))
        what = e.WhichOneof("what")
        if index == 0:
            if what != "file_version" or e.file_version != "brain.Event:2":
                raise BadFile("record 0: not a file_version 'brain.Event:2' record")
            out["file_version"] = e.file_version
        elif what == "summary":
            for v in e.summary.value:
                kind = v.WhichOneof("value")
                if kind == "simple_value":
                    out["scalars"].append({"step": e.step, "tag": v.tag, "value": v.simple_value,
                                           "wall_time": e.wall_time})
                elif kind == "image":
                    w, h = png_size(v.image.encoded_image_string)
                    out["images"].append({"step": e.step, "tag": v.tag, "height": v.image.height,
                                          "width": v.image.width, "colorspace": v.image.colorspace,
                                          "png_width": w, "png_height": h})
        elif what == "session_log" and e.session_log.status == 1:
            out["session_starts"].append(e.step)
        out["records"] += 1
    if out["file_version"] is None:
        raise BadFile("no records")
    return out


def main():
    if len(sys.argv) != 2:
        sys.stderr.write("usage: tb_reader.py EVENT_FILE\n")
        return 2
    try:
        out = read(sys.argv[1])
    except (BadFile, OSError) as err:
        sys.stderr.write("%s: %s\n" % (sys.argv[1], err))
        return 1
    json.dump(out, sys.stdout)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
