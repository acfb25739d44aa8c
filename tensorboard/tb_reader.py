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


# TensorBoard's messages as far as this reader needs them: per message, its fields as
# (name, number, type, oneof); a type is a scalar type name or the full name of a message or enum.
_SCHEMA = {
    "Summary.Image": [("height", 1, "int32", None), ("width", 2, "int32", None), ("colorspace", 3, "int32", None),
                      ("encoded_image_string", 4, "bytes", None)],
    "Summary.Value": [("node_name", 7, "string", None), ("tag", 1, "string", None),
                      ("simple_value", 2, "float", "value"), ("obsolete_old_style_histogram", 3, "bytes", "value"),
                      ("image", 4, ".tbreader.Summary.Image", "value")],
    "Summary": [("value", 1, "repeated .tbreader.Summary.Value", None)],
    "SessionLog": [("status", 1, "enum .tbreader.SessionLog.SessionStatus", None),
                   ("checkpoint_path", 2, "string", None), ("msg", 3, "string", None)],
    "Event": [("wall_time", 1, "double", None), ("step", 2, "int64", None), ("file_version", 3, "string", "what"),
              ("graph_def", 4, "bytes", "what"), ("summary", 5, ".tbreader.Summary", "what"),
              ("session_log", 7, ".tbreader.SessionLog", "what")],
}
_SESSION_STATUS = (("STATUS_UNSPECIFIED", 0), ("START", 1), ("STOP", 2), ("CHECKPOINT", 3))


def event_class():
    fd = descriptor_pb2.FileDescriptorProto(name="tb_reader_event.proto", package="tbreader", syntax="proto3")
    messages = {}
    for full_name, fields in _SCHEMA.items():
        outer, _, inner = full_name.partition(".")
        if outer not in messages:
            messages[outer] = fd.message_type.add(name=outer)
        msg = messages[outer].nested_type.add(name=inner) if inner else messages[outer]
        oneofs = []
        for name, number, ftype, oneof in fields:
            f = msg.field.add(name=name, number=number, label=F.LABEL_OPTIONAL)
            if ftype.startswith("repeated "):
                f.label, ftype = F.LABEL_REPEATED, ftype[len("repeated "):]
            if ftype.startswith("enum "):
                f.type, f.type_name = F.TYPE_ENUM, ftype[len("enum "):]
            elif ftype.startswith("."):
                f.type, f.type_name = F.TYPE_MESSAGE, ftype
            else:
                f.type = getattr(F, "TYPE_" + ftype.upper())
            if oneof:
                if oneof not in oneofs:
                    oneofs.append(oneof)
                    msg.oneof_decl.add(name=oneof)
                f.oneof_index = oneofs.index(oneof)
    status = messages["SessionLog"].enum_type.add(name="SessionStatus")
    for name, number in _SESSION_STATUS:
        status.value.add(name=name, number=number)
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
