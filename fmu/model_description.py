"""modelDescription.xml (FMI 2.0), written from the variable table."""

from __future__ import annotations

import xml.etree.ElementTree as ET

from .variables import DERIVATIVES, MODEL_NAME, OUTPUTS, VARIABLES

__all__ = ["UNIT_DEFINITIONS", "model_description_xml", "model_description_xml_3", "build_description_xml"]

# Unit name -> SI base-unit exponents, for <UnitDefinitions>.
UNIT_DEFINITIONS: dict[str, dict[str, int]] = {
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "kg": {"kg": 1},
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "kg.m2": {"kg": 1, "m": 2},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
    "s": {"s": 1},
    "J": {"kg": 1, "m": 2, "s": -2},
    "1": {},
}


def _real_attributes(v) -> dict[str, str]:
    attrs = {"unit": v.unit}
    if v.derivative_of is not None:
        attrs["derivative"] = str(_index(v.derivative_of))
    if v.start is not None:
        attrs["start"] = repr(float(v.start))
    if v.minimum == "non-negative":
        attrs["min"] = "0"
    return attrs


def _index(name: str) -> int:
    """1-based position of a variable in ModelVariables, as ModelStructure refers to it."""
    return next(i for i, v in enumerate(VARIABLES, start=1) if v.name == name)


_DESCRIPTION = ("Spherical rolling robot with a pendulum drive, rolling about one axis (Kayacan et al. 2013); "
                "equations of motion derived by CasADi")
_LOG_CATEGORIES = (("logCalls", "every FMI function call"), ("logStatusError", "calls that return an error"),
                   ("logStatusDiscard", "calls that return a discard"))


def _common_sections(root):
    """UnitDefinitions, LogCategories and DefaultExperiment: the same in FMI 2.0 and 3.0."""
    units = ET.SubElement(root, "UnitDefinitions")
    for name in sorted({v.unit for v in VARIABLES}):
        unit = ET.SubElement(units, "Unit", {"name": name})
        ET.SubElement(unit, "BaseUnit", {k: str(e) for k, e in UNIT_DEFINITIONS[name].items()})
    categories = ET.SubElement(root, "LogCategories")
    for name, description in _LOG_CATEGORIES:
        ET.SubElement(categories, "Category", {"name": name, "description": description})
    ET.SubElement(root, "DefaultExperiment", {"startTime": "0", "stopTime": "15", "stepSize": "0.001"})


def _xml_bytes(root) -> bytes:
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8") + b"\n"


def model_description_xml(guid: str, dependencies: dict, generation_tool: str, source_files: list[str]) -> bytes:
    """The complete modelDescription.xml for both Model Exchange and Co-Simulation."""
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0",
        "modelName": MODEL_NAME,
        "guid": guid,
        "description": _DESCRIPTION,
        "generationTool": generation_tool,
        "variableNamingConvention": "structured",
        "numberOfEventIndicators": "0",
    })
    common = {"modelIdentifier": MODEL_NAME, "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "true",
              "providesDirectionalDerivative": "true", "canNotUseMemoryManagementFunctions": "false"}
    interfaces = [
        ET.SubElement(root, "ModelExchange", {**common, "completedIntegratorStepNotNeeded": "true"}),
        ET.SubElement(root, "CoSimulation", {**common, "canHandleVariableCommunicationStepSize": "true",
                                             "canInterpolateInputs": "false", "maxOutputDerivativeOrder": "0"}),
    ]
    for interface in interfaces:  # a source FMU: importers compile these files from sources/
        files = ET.SubElement(interface, "SourceFiles")
        for name in source_files:
            ET.SubElement(files, "File", {"name": name})

    _common_sections(root)

    variables = ET.SubElement(root, "ModelVariables")
    for v in VARIABLES:
        attrs = {"name": v.name, "valueReference": str(v.vr), "description": v.description,
                 "causality": v.causality, "variability": v.variability}
        if v.initial is not None:
            attrs["initial"] = v.initial
        sv = ET.SubElement(variables, "ScalarVariable", attrs)
        ET.SubElement(sv, "Real", _real_attributes(v))

    structure = ET.SubElement(root, "ModelStructure")

    def unknowns(parent_tag, group, key):
        parent = ET.SubElement(structure, parent_tag)
        for v in group:
            deps = dependencies[v.name][key]
            ET.SubElement(parent, "Unknown", {"index": str(_index(v.name)),
                                              "dependencies": " ".join(str(_index(d)) for d in deps)})

    unknowns("Outputs", OUTPUTS, "dynamic")
    unknowns("Derivatives", DERIVATIVES, "dynamic")
    unknowns("InitialUnknowns", sorted(OUTPUTS + DERIVATIVES, key=lambda v: v.vr), "initial")
    return _xml_bytes(root)


def model_description_xml_3(token: str, dependencies: dict, generation_tool: str) -> bytes:
    """The FMI 3.0 modelDescription.xml from the same table: Float64 variables, references by value reference."""
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "3.0", "modelName": MODEL_NAME, "instantiationToken": token, "description": _DESCRIPTION,
        "generationTool": generation_tool, "variableNamingConvention": "structured",
    })
    common = {"modelIdentifier": MODEL_NAME, "canGetAndSetFMUState": "true", "canSerializeFMUState": "true",
              "providesDirectionalDerivatives": "true"}
    ET.SubElement(root, "ModelExchange", {**common, "needsCompletedIntegratorStep": "false"})
    ET.SubElement(root, "CoSimulation", {**common, "canHandleVariableCommunicationStepSize": "true",
                                         "hasEventMode": "false", "maxOutputDerivativeOrder": "0"})
    _common_sections(root)
    variables = ET.SubElement(root, "ModelVariables")
    vr_of = {v.name: v.vr for v in VARIABLES}
    for v in VARIABLES:
        attrs = {"name": v.name, "valueReference": str(v.vr), "description": v.description,
                 "causality": v.causality, "variability": v.variability}
        if v.initial is not None:
            attrs["initial"] = v.initial
        attrs["unit"] = v.unit
        if v.minimum == "non-negative":
            attrs["min"] = "0"
        if v.start is not None:
            attrs["start"] = repr(float(v.start))
        if v.derivative_of is not None:
            attrs["derivative"] = str(vr_of[v.derivative_of])
        ET.SubElement(variables, "Float64", attrs)
    structure = ET.SubElement(root, "ModelStructure")

    def unknowns(tag, group, key):
        for v in group:
            ET.SubElement(structure, tag, {"valueReference": str(v.vr), "dependencies": " ".join(
                str(vr_of[d]) for d in dependencies[v.name][key])})

    unknowns("Output", OUTPUTS, "dynamic")
    unknowns("ContinuousStateDerivative", DERIVATIVES, "dynamic")
    unknowns("InitialUnknown", sorted(OUTPUTS + DERIVATIVES, key=lambda v: v.vr), "initial")
    return _xml_bytes(root)


def build_description_xml(source_files: list[str]) -> bytes:
    """sources/buildDescription.xml of an FMI 3.0 source FMU."""
    root = ET.Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    configuration = ET.SubElement(root, "BuildConfiguration", {"modelIdentifier": MODEL_NAME})
    file_set = ET.SubElement(configuration, "SourceFileSet", {"language": "C99"})
    for name in source_files:
        ET.SubElement(file_set, "SourceFile", {"name": name})
    return _xml_bytes(root)
