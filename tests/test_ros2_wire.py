"""rmw_zenoh's wire format, byte for byte, on the fixed examples of its own documentation.

Sources (ros2/rmw_zenoh): ``docs/design.md``, sections "Topic and Service name mapping to
Zenoh key expressions" (data keys), "Graph Cache" (liveliness tokens of the demo_nodes_cpp
talker and listener) and "Publishers" (the attachment layout);
``rmw_zenoh_cpp/src/detail/liveliness_utils.cpp`` (``qos_to_keyexpr``, the GID from the
token's XXH3-128 hash) and ``qos.cpp`` (the defaults the QoS chunk leaves out);
``rmw_zenoh_cpp/src/detail/cdr.cpp`` (fastcdr in DDS_CDR mode, native little-endian).
"""

from __future__ import annotations

import sys

import numpy as np
import pytest

from online_trav.ros2.interfaces import IMAGE, NO_TYPE_HASH, STRING, Interfaces
from online_trav.ros2.messages import mask_image, score_image, status_message
from online_trav.ros2.pairing import Stamped, StampPairer
from online_trav.ros2.participant import MissingExtra, import_zenoh
from online_trav.ros2.wire import (
    SENSOR_DATA,
    TF_STATIC,
    Attachment,
    NodeName,
    QoS,
    dds_type_name,
    entity_gid,
    graph_keyexpr,
    qualify,
    ros_type_name,
    topic_keyexpr,
)

STRING_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
ADD_TWO_INTS = "example_interfaces::srv::dds_::AddTwoInts_"
ADD_TWO_INTS_HASH = "RIHS01_e118de6bf5eeb66a2491b5bda11202e7b68f198d6f67922cf30364858239c81a"
JAZZY = Interfaces("jazzy")


def test_data_key_expressions_of_the_design_document():
    string = dds_type_name(STRING)
    assert string == "std_msgs::msg::dds_::String_" and ros_type_name(string) == STRING
    assert JAZZY.type_hash(STRING) == STRING_HASH  # the hash is computed, not tabled
    assert topic_keyexpr(0, qualify("chatter"), string, STRING_HASH) == (
        "0/chatter/std_msgs::msg::dds_::String_/" + STRING_HASH
    )
    assert topic_keyexpr(0, qualify("chatter", "/robot1"), string, STRING_HASH) == (
        "0/robot1/chatter/std_msgs::msg::dds_::String_/" + STRING_HASH
    )
    assert topic_keyexpr(2, "/add_two_ints", ADD_TWO_INTS, ADD_TWO_INTS_HASH) == (
        "2/add_two_ints/" + ADD_TWO_INTS + "/" + ADD_TWO_INTS_HASH
    )
    assert qualify("~/score", "/", "online_trav") == "/online_trav/score"
    assert Interfaces("humble").type_hash(IMAGE) == NO_TYPE_HASH
    for distro in ("kilted", "rolling"):  # Jazzy's message definitions, so Jazzy's hashes
        assert Interfaces(distro).type_hash(IMAGE) == JAZZY.type_hash(IMAGE)
    # the image hash other implementations table for Jazzy
    assert JAZZY.type_hash(IMAGE) == (
        "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47"
    )


def test_liveliness_tokens_of_the_design_document():
    string = dds_type_name(STRING)
    listener = NodeName(2, "aac3178e146ba6f1fc6e6a4085e77f21", 0, "listener")
    assert listener.token() == "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/0/NN/%/%/listener"
    assert listener.entity_token(10, "MS", "/chatter", string, STRING_HASH, QoS(depth=10)) == (
        "@ros2_lv/2/aac3178e146ba6f1fc6e6a4085e77f21/0/10/MS/%/%/listener/%chatter/"
        f"std_msgs::msg::dds_::String_/{STRING_HASH}/::,10:,:,:,,"
    )
    talker = NodeName(2, "8b20917502ee955ac4476e0266340d5c", 0, "talker")
    assert talker.entity_token(10, "MP", "/chatter", string, STRING_HASH, QoS(depth=7)) == (
        "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/"
        f"std_msgs::msg::dds_::String_/{STRING_HASH}/::,7:,:,:,,"
    )
    assert graph_keyexpr(2) == "@ros2_lv/2/**"
    # qos_to_keyexpr with rmw's enum values: BEST_EFFORT 2, TRANSIENT_LOCAL 1; default depth 42
    assert SENSOR_DATA.keyexpr() == "2::,5:,:,:,,"
    assert TF_STATIC.keyexpr() == ":1:,1:,:,:,,"
    assert QoS(depth=42).keyexpr() == "::,:,:,:,,"
    ns = NodeName(0, "1", 0, "cam", namespace="/robot1/front")
    assert ns.token() == "@ros2_lv/0/1/0/0/NN/%/%robot1%front/cam"


def test_attachment_bytes():
    gid = bytes(range(16))
    encoded = Attachment(1, 1_700_000_000_123_456_789, gid).encode()
    # seq int64 LE, timestamp int64 LE, GID length (1 byte, 16), GID
    assert encoded == bytes.fromhex("0100000000000000" "15cd853dfe9c9717" "10") + gid
    assert Attachment.decode(encoded) == Attachment(1, 1_700_000_000_123_456_789, gid)
    with pytest.raises(ValueError, match="33"):
        Attachment.decode(encoded[:-1])
    # rmw_zenoh writes it with zenoh's serializer (int64, int64, std::array<uint8_t, 16>)
    ext = pytest.importorskip("zenoh.ext")
    serialized = ext.z_serialize((ext.Int64(1), ext.Int64(5), [ext.UInt8(b) for b in gid]))
    assert Attachment(1, 5, gid).encode() == serialized.to_bytes()


def test_gid_is_the_tokens_xxh3_128_low_half_first():
    xxhash = pytest.importorskip("xxhash")
    token = "@ros2_lv/0/1/0/0/NN/%/%/listener"
    canonical = xxhash.xxh3_128_digest(token.encode())  # big-endian: high 64 bits first
    assert entity_gid(token) == canonical[8:][::-1] + canonical[:8][::-1]


def test_cdr_bytes_of_the_outgoing_messages():
    Header, Time = JAZZY.store.types["std_msgs/msg/Header"], JAZZY.store.types[
        "builtin_interfaces/msg/Time"
    ]
    header = Header(stamp=Time(sec=7, nanosec=9), frame_id="cam")
    score = score_image(JAZZY, header, np.array([[0.5]], np.float32))
    expected = bytes.fromhex(
        "00010000"  # encapsulation: CDR, little-endian
        "07000000" "09000000"  # stamp
        "04000000" "63616d00"  # frame_id "cam"
        "01000000" "01000000"  # height, width
        "06000000" "33324643310000"  # encoding "32FC1", is_bigendian 0
        "00"  # padding to the 4-byte step
        "04000000"  # step
        "04000000" "0000003f"  # data: one float32 0.5
    )
    assert JAZZY.serialize(score, IMAGE) == expected
    mask = mask_image(JAZZY, header, np.array([[0.2, 0.7]], np.float32), 0.5)
    assert (mask.encoding, mask.step, list(mask.data)) == ("mono8", 2, [0, 255])
    text = JAZZY.serialize(status_message(JAZZY, {"frame": 1}), STRING)
    assert text == bytes.fromhex("00010000" "0c000000") + b'{"frame":1}\x00'  # length with NUL


def test_pairing_by_stamp():
    pairer = StampPairer(tolerance_s=0.05, wait_s=1.0)
    pairer.add_scan(Stamped(0.99, "s0"))
    pairer.add_image(Stamped(1.0, "i0", arrival=0.0))
    pairer.add_image(Stamped(1.04, "i1", arrival=0.0))
    assert pairer.ready(now=0.1) == []  # a nearer scan may still come
    pairer.add_scan(Stamped(1.045, "s1"))
    out = pairer.ready(now=0.1)
    assert [(i.item, s.item) for i, s in out] == [("i0", "s0"), ("i1", "s1")]
    pairer.add_image(Stamped(1.2, "i2", arrival=0.0))
    assert pairer.ready(now=0.5) == []
    (image, scan), = pairer.ready(now=1.5)  # waited long enough: no scan within 0.05 s
    assert (image.item, scan, pairer.unpaired) == ("i2", None, 1)


def test_without_the_extra_the_node_says_how_to_get_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "zenoh", None)  # as if not installed
    with pytest.raises(MissingExtra, match=r"pip install -e '\.\[ros2\]'"):
        import_zenoh()
