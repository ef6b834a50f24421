"""fmu/c/fmi2*.h, the project's own FMI 2.0 headers: ABI-identical to the standard's.

A probe states the FMI 2.0 interface in plain C types (base types, enumerator values, struct
layouts, every function type and prototype) as compile-time assertions. It compiles against our
headers, and against FMPy's copy of the standard headers when FMPy is installed, which shows the
probe states the standard. Then: FMI2_FUNCTION_PREFIX renames, FMI2_Export exports under
-fvisibility=hidden.
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
from pathlib import Path

import pytest

from fmu.build import fmi_headers_dir

CC = shutil.which("cc") or shutil.which("gcc")
pytestmark = pytest.mark.skipif(CC is None, reason="no C compiler")

HEADERS = ("fmi2TypesPlatform.h", "fmi2FunctionTypes.h", "fmi2Functions.h")

#: fmi2TypesPlatform.h: typedef name -> the C type it must be
BASE_TYPES = {
    "fmi2Component": "void *",
    "fmi2ComponentEnvironment": "void *",
    "fmi2FMUstate": "void *",
    "fmi2ValueReference": "unsigned int",
    "fmi2Real": "double",
    "fmi2Integer": "int",
    "fmi2Boolean": "int",
    "fmi2Char": "char",
    "fmi2String": "const char *",
    "fmi2Byte": "char",
}
ENUMS = {
    "fmi2Status": ["fmi2OK", "fmi2Warning", "fmi2Discard", "fmi2Error", "fmi2Fatal", "fmi2Pending"],
    "fmi2Type": ["fmi2ModelExchange", "fmi2CoSimulation"],
    "fmi2StatusKind": ["fmi2DoStepStatus", "fmi2PendingStatus", "fmi2LastSuccessfulTime", "fmi2Terminated"],
}
CALLBACKS = {  # member of fmi2CallbackFunctions, in order -> its type
    "logger": "void (*)(void *, const char *, fmi2Status, const char *, const char *, ...)",
    "allocateMemory": "void *(*)(size_t, size_t)",
    "freeMemory": "void (*)(void *)",
    "stepFinished": "void (*)(void *, fmi2Status)",
    "componentEnvironment": "void *",
}
EVENT_INFO = [
    "newDiscreteStatesNeeded",
    "terminateSimulation",
    "nominalsOfContinuousStatesChanged",
    "valuesOfContinuousStatesChanged",
    "nextEventTimeDefined",
]  # int each, then double nextEventTime

C, VR, ST = "void *", "const unsigned int *", "fmi2StatusKind"
#: every FMI 2.0 function: name -> (return type, parameter types), FMI 2.0.x §2.1, §3.2, §4.2
FUNCTIONS: dict[str, tuple[str, tuple[str, ...]]] = {
    "GetTypesPlatform": ("const char *", ("void",)),
    "GetVersion": ("const char *", ("void",)),
    "SetDebugLogging": ("fmi2Status", (C, "int", "size_t", "const char *const *")),
    "Instantiate": (
        "void *",
        ("const char *", "fmi2Type", "const char *", "const char *", "const fmi2CallbackFunctions *", "int", "int"),
    ),
    "FreeInstance": ("void", (C,)),
    "SetupExperiment": ("fmi2Status", (C, "int", "double", "double", "int", "double")),
    "EnterInitializationMode": ("fmi2Status", (C,)),
    "ExitInitializationMode": ("fmi2Status", (C,)),
    "Terminate": ("fmi2Status", (C,)),
    "Reset": ("fmi2Status", (C,)),
    "GetReal": ("fmi2Status", (C, VR, "size_t", "double *")),
    "GetInteger": ("fmi2Status", (C, VR, "size_t", "int *")),
    "GetBoolean": ("fmi2Status", (C, VR, "size_t", "int *")),
    "GetString": ("fmi2Status", (C, VR, "size_t", "const char **")),
    "SetReal": ("fmi2Status", (C, VR, "size_t", "const double *")),
    "SetInteger": ("fmi2Status", (C, VR, "size_t", "const int *")),
    "SetBoolean": ("fmi2Status", (C, VR, "size_t", "const int *")),
    "SetString": ("fmi2Status", (C, VR, "size_t", "const char *const *")),
    "GetFMUstate": ("fmi2Status", (C, "void **")),
    "SetFMUstate": ("fmi2Status", (C, "void *")),
    "FreeFMUstate": ("fmi2Status", (C, "void **")),
    "SerializedFMUstateSize": ("fmi2Status", (C, "void *", "size_t *")),
    "SerializeFMUstate": ("fmi2Status", (C, "void *", "char *", "size_t")),
    "DeSerializeFMUstate": ("fmi2Status", (C, "const char *", "size_t", "void **")),
    "GetDirectionalDerivative": ("fmi2Status", (C, VR, "size_t", VR, "size_t", "const double *", "double *")),
    "EnterEventMode": ("fmi2Status", (C,)),
    "NewDiscreteStates": ("fmi2Status", (C, "fmi2EventInfo *")),
    "EnterContinuousTimeMode": ("fmi2Status", (C,)),
    "CompletedIntegratorStep": ("fmi2Status", (C, "int", "int *", "int *")),
    "SetTime": ("fmi2Status", (C, "double")),
    "SetContinuousStates": ("fmi2Status", (C, "const double *", "size_t")),
    "GetDerivatives": ("fmi2Status", (C, "double *", "size_t")),
    "GetEventIndicators": ("fmi2Status", (C, "double *", "size_t")),
    "GetContinuousStates": ("fmi2Status", (C, "double *", "size_t")),
    "GetNominalsOfContinuousStates": ("fmi2Status", (C, "double *", "size_t")),
    "SetRealInputDerivatives": ("fmi2Status", (C, VR, "size_t", "const int *", "const double *")),
    "GetRealOutputDerivatives": ("fmi2Status", (C, VR, "size_t", "const int *", "double *")),
    "DoStep": ("fmi2Status", (C, "double", "double", "int")),
    "CancelStep": ("fmi2Status", (C,)),
    "GetStatus": ("fmi2Status", (C, ST, "fmi2Status *")),
    "GetRealStatus": ("fmi2Status", (C, ST, "double *")),
    "GetIntegerStatus": ("fmi2Status", (C, ST, "int *")),
    "GetBooleanStatus": ("fmi2Status", (C, ST, "int *")),
    "GetStringStatus": ("fmi2Status", (C, ST, "const char **")),
}


def probe_source() -> str:
    """C11 compile-time assertions of the whole interface (``__builtin_types_compatible_p``
    compares types exactly, pointee qualifiers included; an enum only matches itself)."""

    def same(a: str, b: str, what: str) -> str:
        return f'_Static_assert(__builtin_types_compatible_p({a}, {b}), "{what}");'

    out = [
        "#include <stddef.h>",
        '#include "fmi2Functions.h"',
        '_Static_assert(sizeof fmi2Version == sizeof "2.0", "fmi2Version");',  # the values: test_fmi2_export_...
        '_Static_assert(sizeof fmi2TypesPlatform == sizeof "default", "fmi2TypesPlatform");',
        '_Static_assert(fmi2True == 1 && fmi2False == 0, "fmi2True/fmi2False");',
    ]
    out += [same(name, ctype, name) for name, ctype in BASE_TYPES.items()]
    for enum, members in ENUMS.items():
        out.append(f'_Static_assert(sizeof({enum}) == sizeof(int), "{enum} size");')
        out += [f'_Static_assert({m} == {i}, "{m}");' for i, m in enumerate(members)]
    for k, (member, ctype) in enumerate(CALLBACKS.items()):
        out.append(same(f"__typeof__(((fmi2CallbackFunctions *)0)->{member})", ctype, member))
        out.append(f'_Static_assert(offsetof(fmi2CallbackFunctions, {member}) == {k} * sizeof(void *), "{member}");')
    out.append(f'_Static_assert(sizeof(fmi2CallbackFunctions) == {len(CALLBACKS)} * sizeof(void *), "callbacks");')
    for k, member in enumerate(EVENT_INFO):
        out.append(same(f"__typeof__(((fmi2EventInfo *)0)->{member})", "int", member))
        out.append(f'_Static_assert(offsetof(fmi2EventInfo, {member}) == {k} * sizeof(int), "{member}");')
    out.append(same("__typeof__(((fmi2EventInfo *)0)->nextEventTime)", "double", "nextEventTime"))
    out.append('_Static_assert(offsetof(fmi2EventInfo, nextEventTime) == 24 && sizeof(fmi2EventInfo) == 32, "event");')
    for name, (ret, params) in FUNCTIONS.items():
        ftype = f"{ret} ({', '.join(params)})"
        out.append(same(f"fmi2{name}TYPE", ftype, f"fmi2{name}TYPE"))
        out.append(same(f"__typeof__(fmi2{name})", f"fmi2{name}TYPE", f"fmi2{name} prototype"))
    return "\n".join(out) + "\n"


def compile_probe(include: Path, tmp_path: Path, source: str, *flags: str) -> subprocess.CompletedProcess[str]:
    src = tmp_path / "probe.c"
    src.write_text(source)
    assert CC is not None
    return subprocess.run(
        [
            CC,
            "-std=c11",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-pedantic-errors",
            "-fsyntax-only",
            f"-I{include}",
            *flags,
            str(src),
        ],
        capture_output=True,
        text=True,
        check=False,
    )


def test_the_headers_are_ours_and_say_so() -> None:
    d = fmi_headers_dir()
    assert d == Path(__file__).resolve().parents[2] / "fmu" / "c"
    for h in HEADERS:
        comment = " ".join((d / h).read_text().split("*/")[0].replace("*", " ").split())
        assert "ebplan's own header set declaring the FMI 2.0 interface" in comment, h
        assert "ABI-identical" in comment, h
    assert len(FUNCTIONS) == 44  # 25 common, 10 Model Exchange, 9 Co-Simulation


def test_our_headers_match_the_standard_declarations(tmp_path: Path) -> None:
    proc = compile_probe(fmi_headers_dir(), tmp_path, probe_source())
    assert proc.returncode == 0, proc.stderr


def test_the_probe_states_the_standard_headers(tmp_path: Path) -> None:
    """The same assertions hold for FMPy's copy of the Modelica Association's headers."""
    fmpy = pytest.importorskip("fmpy")
    ref = Path(fmpy.__file__).resolve().parent / "c-code"
    if not (ref / "fmi2Functions.h").is_file():
        pytest.skip(f"no FMI 2.0 headers in {ref}")
    proc = compile_probe(ref, tmp_path, probe_source())
    assert proc.returncode == 0, proc.stderr


def test_the_probe_catches_a_wrong_declaration(tmp_path: Path) -> None:
    broken = tmp_path / "broken"
    broken.mkdir()
    for h in HEADERS:
        shutil.copy(fmi_headers_dir() / h, broken / h)
    types = broken / "fmi2FunctionTypes.h"
    text = types.read_text()
    at = text.index("const fmi2Real value[]", text.index("fmi2SetRealTYPE("))
    types.write_text(text[:at] + text[at + len("const ") :])  # fmi2SetRealTYPE loses the const of its values
    proc = compile_probe(broken, tmp_path, probe_source())
    assert proc.returncode != 0
    assert "fmi2SetRealTYPE" in proc.stderr


def test_function_prefix_renames_every_function(tmp_path: Path) -> None:
    """With FMI2_FUNCTION_PREFIX=ebp_ the name fmi2X is ebp_fmi2X (declared by the header)."""
    source = (
        '#include "fmi2Functions.h"\n'
        + "\n".join(f"extern fmi2{n}TYPE ebp_fmi2{n};\nfmi2{n}TYPE *use_{n} = &fmi2{n};" for n in FUNCTIONS)
        + "\n"
    )
    proc = compile_probe(fmi_headers_dir(), tmp_path, source, "-DFMI2_FUNCTION_PREFIX=ebp_")
    assert proc.returncode == 0, proc.stderr
    proc = compile_probe(
        fmi_headers_dir(), tmp_path, '#include "fmi2Functions.h"\nfmi2DoStepTYPE *p = &ebp_fmi2DoStep;\n'
    )
    assert proc.returncode != 0  # without the prefix there is no such name


def test_fmi2_export_exports_under_hidden_visibility(tmp_path: Path) -> None:
    src = tmp_path / "lib.c"
    src.write_text(
        '#include "fmi2Functions.h"\n'
        "const char *fmi2GetVersion(void) { return fmi2Version; }\n"
        "const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }\n"
        "int not_exported(void) { return 1; }\n"
    )
    lib = tmp_path / "lib.so"
    assert CC is not None
    subprocess.run(
        [CC, "-std=c99", "-shared", "-fPIC", "-fvisibility=hidden", f"-I{fmi_headers_dir()}", str(src), "-o", str(lib)],
        check=True,
    )
    dll = ctypes.CDLL(str(lib))
    dll.fmi2GetVersion.restype = ctypes.c_char_p
    dll.fmi2GetTypesPlatform.restype = ctypes.c_char_p
    assert dll.fmi2GetVersion() == b"2.0"
    assert dll.fmi2GetTypesPlatform() == b"default"
    assert not hasattr(dll, "not_exported")
