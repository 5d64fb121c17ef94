"""A small JUnit XML writer (the format CI systems read test results from).

The document has the shape every JUnit reader accepts (Jenkins, GitLab, GitHub Actions test
reporters, ``junitparser``)::

    <?xml version="1.0" encoding="utf-8"?>
    <testsuites name="..." tests="N" failures="F" errors="0" skipped="0" time="T">
      <testsuite name="..." tests="n" failures="f" errors="0" skipped="0" time="t"
                 timestamp="2024-06-01T12:00:00">
        <properties><property name="controller" value="avo"/></properties>
        <testcase classname="..." name="..." time="t">
          <properties><property name="pass_probability_at_limit" value="0.04"/></properties>
          <failure message="one line" type="RequirementFailed">details</failure>
          <system-out>what was measured</system-out>
        </testcase>
      </testsuite>
    </testsuites>

The counts (``tests``, ``failures``, ``errors``, ``skipped``) are computed from the cases,
never passed in, so they cannot disagree with the content. Text is made safe for XML 1.0:
characters XML cannot carry at all (most C0 control characters, lone surrogates, U+FFFE and
U+FFFF) are replaced by U+FFFD, carriage returns become line feeds, and ElementTree escapes
``&``, ``<``, ``>`` and quotes. Times are seconds.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["JUnitCase", "JUnitSuite", "junit_xml", "write_junit", "xml_safe"]

# XML 1.0 Char ::= #x9 | #xA | #xD | [#x20-#xD7FF] | [#xE000-#xFFFD] | [#x10000-#x10FFFF]
_INVALID_XML = re.compile("[^\t\n\r\u0020-\ud7ff\ue000-\ufffd\U00010000-\U0010ffff]")


def xml_safe(text: object) -> str:
    """``str(text)`` with every character XML 1.0 cannot represent replaced by U+FFFD, and
    line ends as ``\\n`` (an XML parser turns a carriage return in text into a line feed)."""
    text = str(text).replace("\r\n", "\n").replace("\r", "\n")
    return _INVALID_XML.sub("\ufffd", text)


@dataclass
class JUnitCase:
    """One ``<testcase>``.

    Attributes
    ----------
    name : str
        Test name (here: the requirement).
    classname : str
        Dotted group name readers show as the "class" (here: gate and scenario).
    time_s : float
        Duration (s).
    failure : str, optional
        One-line failure message; None when the case passed.
    failure_text : str
        Failure details (the numbers, the replay commands).
    failure_type : str
        ``type`` attribute of ``<failure>``.
    skipped : str, optional
        Reason the case was skipped (None: not skipped).
    system_out : str
        Free text attached to the case (``<system-out>``), e.g. what was measured.
    properties : mapping of str to str
        ``<properties>`` of the case (as pytest writes them; readers that do not know them
        ignore them).
    """

    name: str
    classname: str
    time_s: float = 0.0
    failure: str | None = None
    failure_text: str = ""
    failure_type: str = "RequirementFailed"
    skipped: str | None = None
    system_out: str = ""
    properties: Mapping[str, str] = field(default_factory=dict)

    @property
    def failed(self) -> bool:
        """The case has a ``<failure>``."""
        return self.failure is not None


@dataclass
class JUnitSuite:
    """One ``<testsuite>``.

    Attributes
    ----------
    name : str
        Suite name.
    cases : list of JUnitCase
    time_s : float
        Duration (s).
    timestamp : str
        ISO 8601 start time (``YYYY-MM-DDTHH:MM:SS``), or "" to omit.
    properties : mapping of str to str
        ``<properties>`` of the suite (controller, seed, ...).
    """

    name: str
    cases: list[JUnitCase] = field(default_factory=list)
    time_s: float = 0.0
    timestamp: str = ""
    properties: Mapping[str, str] = field(default_factory=dict)

    @property
    def tests(self) -> int:
        """Number of cases."""
        return len(self.cases)

    @property
    def failures(self) -> int:
        """Number of failed cases."""
        return sum(1 for c in self.cases if c.failed)

    @property
    def skipped(self) -> int:
        """Number of skipped cases."""
        return sum(1 for c in self.cases if c.skipped is not None and not c.failed)


def _seconds(t: float) -> str:
    return f"{max(float(t), 0.0):.3f}"


def _properties(parent: ET.Element, values: Mapping[str, str]) -> None:
    if values:
        props = ET.SubElement(parent, "properties")
        for k, v in values.items():
            p = ET.SubElement(props, "property")
            p.set("name", xml_safe(k))
            p.set("value", xml_safe(v))


def junit_xml(suites: Sequence[JUnitSuite], name: str = "avo-verify") -> str:
    """The JUnit XML document of ``suites`` (UTF-8 text with an XML declaration).

    Parameters
    ----------
    suites : sequence of JUnitSuite
    name : str
        ``name`` of the ``<testsuites>`` root.

    Returns
    -------
    str
        The document; ``xml.etree.ElementTree.fromstring`` parses it back.
    """
    root = ET.Element("testsuites")
    root.set("name", xml_safe(name))
    root.set("tests", str(sum(s.tests for s in suites)))
    root.set("failures", str(sum(s.failures for s in suites)))
    root.set("errors", "0")
    root.set("skipped", str(sum(s.skipped for s in suites)))
    root.set("time", _seconds(sum(s.time_s for s in suites)))
    for s in suites:
        el = ET.SubElement(root, "testsuite")
        el.set("name", xml_safe(s.name))
        el.set("tests", str(s.tests))
        el.set("failures", str(s.failures))
        el.set("errors", "0")
        el.set("skipped", str(s.skipped))
        el.set("time", _seconds(s.time_s))
        if s.timestamp:
            el.set("timestamp", xml_safe(s.timestamp))
        _properties(el, s.properties)
        for c in s.cases:
            tc = ET.SubElement(el, "testcase")
            tc.set("classname", xml_safe(c.classname))
            tc.set("name", xml_safe(c.name))
            tc.set("time", _seconds(c.time_s))
            _properties(tc, c.properties)
            if c.failed:
                f = ET.SubElement(tc, "failure")
                f.set("message", xml_safe(c.failure))
                f.set("type", xml_safe(c.failure_type))
                f.text = xml_safe(c.failure_text)
            elif c.skipped is not None:
                sk = ET.SubElement(tc, "skipped")
                sk.set("message", xml_safe(c.skipped))
            if c.system_out:
                so = ET.SubElement(tc, "system-out")
                so.text = xml_safe(c.system_out)
    ET.indent(root, space="  ")
    body = ET.tostring(root, encoding="unicode")
    return '<?xml version="1.0" encoding="utf-8"?>\n' + body + "\n"


def write_junit(path: str | Path, suites: Sequence[JUnitSuite], name: str = "avo-verify") -> Path:
    """Write :func:`junit_xml` to ``path`` (parent directories created); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(junit_xml(suites, name), encoding="utf-8")
    return path
