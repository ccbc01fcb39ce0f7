"""The one MAVLink URL grammar of the companion (``--connection``) and the SITL stub (``--mavlink``).

Every form either parser accepted before they were merged still parses to the same place, and a
bad URL is one line naming the URL, the problem and the forms expected (pure: no sockets).
"""

from __future__ import annotations

import pytest

from companion.mavlink import parse_url
from sitl_stub.server import open_vehicle_link


@pytest.mark.parametrize(("url", "kind", "where"), [
    # the companion's forms (pymavlink's spelling, MAVSDK's scheme://, udp: for udpin)
    ("udpin:0.0.0.0:14540", "udpin", ("0.0.0.0", 14540)),
    ("udpin://:14540", "udpin", ("0.0.0.0", 14540)),
    ("udpin::14540", "udpin", ("0.0.0.0", 14540)),
    ("udp:127.0.0.1:14550", "udpin", ("127.0.0.1", 14550)),
    ("udpout:localhost:14580", "udpout", ("localhost", 14580)),
    ("udpout://127.0.0.1:14580", "udpout", ("127.0.0.1", 14580)),
    ("udpbcast:192.168.1.255:14550", "udpbcast", ("192.168.1.255", 14550)),
    ("tcp:127.0.0.1:5760", "tcp", ("127.0.0.1", 5760)),
    ("tcp://127.0.0.1:5760", "tcp", ("127.0.0.1", 5760)),
    # the SITL stub's forms (its --mavlink default and its docs' examples)
    ("udpout:127.0.0.1:14540", "udpout", ("127.0.0.1", 14540)),
    ("udpin:127.0.0.1:14550", "udpin", ("127.0.0.1", 14550)),
    ("udpout:vehicle-1.local:65535", "udpout", ("vehicle-1.local", 65535)),
    ("udpin:0.0.0.0:1", "udpin", ("0.0.0.0", 1)),
    ("  udpout:127.0.0.1:14540\n", "udpout", ("127.0.0.1", 14540)),  # a config value's stray whitespace
])
def test_network_urls_of_both_ends_parse(url: str, kind: str, where: tuple[str, int]) -> None:
    parsed = parse_url(url)
    assert (parsed.kind, (parsed.host, parsed.port)) == (kind, where)
    assert parsed.datagram == kind.startswith("udp") and parsed.url == url


@pytest.mark.parametrize(("url", "device", "baud"), [
    ("/dev/ttyUSB0", "/dev/ttyUSB0", 115200), ("/dev/ttyACM0,57600", "/dev/ttyACM0", 57600),
    ("serial:///dev/ttyTHS1:921600", "/dev/ttyTHS1", 921600), ("serial:/dev/serial0", "/dev/serial0", 115200),
    ("serial:/dev/ttyS0,57600", "/dev/ttyS0", 57600),
])
def test_serial_urls_parse_with_optional_baud(url: str, device: str, baud: int) -> None:
    parsed = parse_url(url)
    assert (parsed.kind, parsed.device, parsed.baud, parsed.datagram) == ("serial", device, baud, False)


@pytest.mark.parametrize(("url", "reason"), [
    ("", "empty"), ("   ", "empty"),
    ("udpin:0.0.0.0", "missing :PORT"), ("udpout:127.0.0.1", "missing :PORT"),
    ("udpin:0.0.0.0:99999", "outside 1..65535"), ("udpout:127.0.0.1:70000", "outside 1..65535"),
    ("udpout:127.0.0.1:0", "outside 1..65535"),
    ("udpout::14540", "empty host"), ("tcp::5760", "empty host"), ("udpbcast::14550", "empty host"),
    ("bogus:1.2.3.4:5", "unknown scheme 'bogus'"), ("127.0.0.1:14550", "unknown scheme"),
    ("udpin:1.2.3.4:x", "port 'x' is not a number"), ("udpout:127.0.0.1:port", "port 'port' is not a number"),
    ("udpout:127.0.0.1:-5", "is not a number"), ("/dev/ttyUSB0,12345", "not a standard serial speed"),
    ("/dev/ttyUSB0,fast", "baud 'fast' is not a number"), ("serial:", "empty serial device path"),
    ("tcp:bad host:1", "not a hostname"), ("udpin", "no scheme"),
])
def test_bad_urls_are_one_line_naming_the_url_and_the_problem(url: str, reason: str) -> None:
    with pytest.raises(ValueError) as info:
        parse_url(url)
    text = str(info.value)
    assert repr(url) in text and reason in text and "udpin:HOST:PORT" in text and "\n" not in text


@pytest.mark.parametrize("url", ["tcp:127.0.0.1:5760", "/dev/ttyUSB0", "serial:/dev/ttyS0:57600"])
def test_the_stub_refuses_stream_kinds_by_name_before_opening_anything(url: str) -> None:
    with pytest.raises(ValueError) as info:
        open_vehicle_link(url)
    text = str(info.value)
    assert repr(url) in text and "UDP only" in text and "udpout:HOST:PORT" in text and "\n" not in text


def test_the_stub_reports_a_malformed_url_with_the_shared_message() -> None:
    with pytest.raises(ValueError, match=r"'udpout:127\.0\.0\.1:port'.*port 'port' is not a number"):
        open_vehicle_link("udpout:127.0.0.1:port")
