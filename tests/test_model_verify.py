"""Stack verification and loading on real exported stacks (random weights): passes when intact, fails
naming the file on one changed byte, a renamed output, a wrong shape; the CLI; the runtime path never
imports torch."""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import onnx
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from models.defaults import paper_stack_spec
from models.errors import ManifestError, ModelInputError, StackNotFoundError, StackVerificationError
from models.export import StackNetworks, export_graph, export_stack
from models.manifest import MANIFEST_NAME, StackRole, load_manifest
from models.stack import load_stack
from models.verify import sha256_hex, verify_stack
from runtime.cli.main import app

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def fresh_stack(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("stacks") / "fresh"
    export_stack(StackNetworks.random(7), paper_stack_spec(data="random weights", tool="tests", seed=7), out)
    return out


@pytest.fixture()
def stack(fresh_stack: Path, tmp_path: Path) -> Path:
    """A private copy of the fresh stack that a test may damage."""
    return Path(shutil.copytree(fresh_stack, tmp_path / "stack"))


def _rehash(stack: Path, role: StackRole) -> None:
    """Set the manifest's sha256 of ``role`` to the file's current bytes (so only the graph check fires)."""
    m = json.loads((stack / MANIFEST_NAME).read_text())
    m["files"][role.value]["sha256"] = sha256_hex((stack / f"{role.value}.onnx").read_bytes())
    (stack / MANIFEST_NAME).write_text(json.dumps(m))


def test_fresh_stack_verifies_and_loads(fresh_stack: Path) -> None:
    report = verify_stack(fresh_stack)
    assert report.ok, report.issues
    assert [f.role for f in report.files] == list(StackRole)
    m = load_manifest(fresh_stack)
    assert all(f.sha256 == m.files.get(f.role).sha256 for f in report.files)
    assert m.provenance.seed == 7 and m.provenance.code_version
    assert all(m.provenance.metrics[f"parity_max_abs.{r.value}"] <= 1e-5 for r in StackRole)
    s = load_stack(fresh_stack)
    pts = np.random.default_rng(0).random((256, 3)).astype(np.float32) * 0.1
    z = s.encode(pts[None])
    assert z.shape == (1, 256) and z.dtype == np.float32
    assert s.decode(z).shape == (1, 256, 3)
    assert s.reward(z[0], np.zeros((31, 3))).shape == (31,)
    out = s.policy(z, np.zeros((200, 3)))
    assert out.mean.shape == (200, 3) and out.log_std.shape == (3,)
    assert s.reconstruction_error(pts) >= 0.0
    assert s.hashes == {**m.hashes(), "manifest": hashlib.sha256(m.to_json().encode()).hexdigest()}


def test_one_changed_byte_fails_naming_the_file(stack: Path) -> None:
    path = stack / "reward.onnx"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))
    report = verify_stack(stack)
    assert not report.ok
    [issue] = report.issues
    assert (issue.file, issue.field) == ("reward.onnx", "sha256")
    with pytest.raises(StackVerificationError) as info:
        load_stack(stack)
    assert info.value.file == "reward.onnx" and info.value.field == "sha256"
    assert "reward.onnx: sha256: expected" in str(info.value)


def test_renamed_output_fails_naming_the_file_and_field(stack: Path) -> None:
    path = stack / "encoder.onnx"
    model = onnx.load_from_string(path.read_bytes())
    for node in model.graph.node:
        node.output[:] = ["embedding" if o == "latent" else o for o in node.output]
    model.graph.output[0].name = "embedding"
    path.write_bytes(model.SerializeToString())
    _rehash(stack, StackRole.ENCODER)
    report = verify_stack(stack)
    fields = [(i.file, i.field, i.expected, i.found) for i in report.issues]
    assert fields == [("encoder.onnx", "outputs[0].name", "'latent'", "'embedding'")]
    with pytest.raises(StackVerificationError, match=r"encoder\.onnx: outputs\[0\]\.name"):
        load_stack(stack)


def test_wrong_shape_fails_naming_the_file(stack: Path) -> None:
    # a decoder exported for 128 points in place of 256 (hash updated: only the graph I/O check can catch it)
    spec = paper_stack_spec(data="x", tool="tests").model_copy(update={"points": 128})
    (stack / "decoder.onnx").write_bytes(
        export_graph(StackRole.DECODER, StackNetworks.random(1, points=128), spec)
    )
    _rehash(stack, StackRole.DECODER)
    report = verify_stack(stack)
    [issue] = report.issues
    assert issue.file == "decoder.onnx" and issue.field == "outputs[0].shape (points)"
    assert (issue.expected, issue.found) == ("['B', 256, 3]", "['B', 128, 3]")
    with pytest.raises(StackVerificationError) as info:
        load_stack(stack)
    assert info.value.file == "decoder.onnx"


def test_external_weights_are_refused_even_where_onnxruntime_would_find_them(
    stack: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the reward network re-saved with its weights beside it: the manifest's sha256 (updated) covers the
    # .onnx bytes only, and onnxruntime, given those bytes, reads the weights from the working directory
    path = stack / "reward.onnx"
    model = onnx.load_from_string(path.read_bytes())
    onnx.save_model(model, str(path), save_as_external_data=True, location="reward.weights", size_threshold=0)
    _rehash(stack, StackRole.REWARD)
    monkeypatch.chdir(stack)  # where onnxruntime looks for the weights of a model given as bytes
    report = verify_stack(stack)
    [issue] = report.issues
    assert (issue.file, issue.field) == ("reward.onnx", "external_data")
    assert "graph.initializer" in issue.found and "'reward.weights'" in issue.found and "more" in issue.found
    with pytest.raises(StackVerificationError, match=r"reward\.onnx: external_data: expected every tensor"):
        load_stack(stack)


def test_without_the_check_onnxruntime_takes_unhashed_weights_from_the_working_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Why the check exists: the project's own session settings build a session from the model's bytes and
    whatever file of that name the working directory holds (a graph whose weights the optimiser does not
    rewrite; the shipped networks re-saved this way fail with "model_path must not be empty" instead)."""
    from onnx import TensorProto, helper, numpy_helper

    from models.session import SessionSettings, create_session
    from models.verify import open_verified_session

    w = numpy_helper.from_array(np.full((4, 4), 2.0, np.float32), "W")
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 4])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 4])
    model = helper.make_model(
        helper.make_graph([helper.make_node("MatMul", ["x", "W"], ["y"])], "g", [x], [y], [w]),
        opset_imports=[helper.make_opsetid("", 17)],
    )
    onnx.save_model(model, str(tmp_path / "m.onnx"), save_as_external_data=True, location="m.bin", size_threshold=0)
    data = (tmp_path / "m.onnx").read_bytes()
    monkeypatch.chdir(tmp_path)
    out = create_session(data, SessionSettings()).run(None, {"x": np.ones((1, 4), np.float32)})[0]
    assert np.array_equal(out, np.full((1, 4), 8.0, np.float32))  # the weights came from m.bin
    spec = SimpleNamespace(file="m.onnx", sha256=sha256_hex(data), inputs=(), outputs=())
    vf = open_verified_session(tmp_path, spec, SessionSettings())  # type: ignore[arg-type]
    assert vf.session is None and [(i.field, "'m.bin'" in i.found) for i in vf.issues] == [("external_data", True)]


def test_external_tensors_are_found_in_nested_graphs_and_constants() -> None:
    from onnx import TensorProto, helper

    from models.onnx_wire import external_tensors

    def ext(name: str) -> onnx.TensorProto:
        t = helper.make_tensor(name, TensorProto.FLOAT, [1], [1.0])
        t.ClearField("float_data")
        t.data_location = TensorProto.EXTERNAL
        entry = t.external_data.add()
        entry.key, entry.value = "location", f"{name}.bin"
        return t

    body_out = [helper.make_tensor_value_info("c", TensorProto.FLOAT, [1])]
    inner = helper.make_graph([helper.make_node("Constant", [], ["c"], value=ext("deep"))], "body", [], body_out)
    outer = helper.make_graph(
        [helper.make_node("If", ["cond"], ["y"], then_branch=inner, else_branch=inner)],
        "g",
        [helper.make_tensor_value_info("cond", TensorProto.BOOL, [])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1])],
        [helper.make_tensor("inside", TensorProto.FLOAT, [1], [2.0])],
    )
    model = helper.make_model(outer).SerializeToString()
    found = external_tensors(model)
    assert [(t.name, t.location) for t in found] == [("deep", "deep.bin"), ("deep", "deep.bin")]
    assert found[0].where == "graph.node.attribute.graph.node.attribute.tensor"
    weight = helper.make_tensor("w", TensorProto.FLOAT, [1], [1.0])
    plain = helper.make_model(helper.make_graph([], "g", [], [], [weight]))
    assert external_tensors(plain.SerializeToString()) == ()
    # a sparse initializer, a function's constant, both training-info graphs, an entry without data_location
    entry_only = helper.make_tensor("entry_only", TensorProto.FLOAT, [1], [1.0])
    entry_only.ClearField("float_data")
    e = entry_only.external_data.add()
    e.key, e.value = "location", "entry.bin"
    idx = helper.make_tensor("idx", TensorProto.INT64, [1], [0])
    sparse = helper.make_sparse_tensor(ext("sparse_values"), idx, [4])
    graph = helper.make_graph([], "g", [], [], [entry_only], sparse_initializer=[sparse])
    model = helper.make_model(graph)
    constant = helper.make_node("Constant", [], ["c"], value=ext("in_fn"))
    fn = helper.make_function("local", "f", [], ["c"], [constant], [])
    model.functions.append(fn)
    info = model.training_info.add()
    info.initialization.CopyFrom(helper.make_graph([], "init", [], [], [ext("init_w")]))
    info.algorithm.CopyFrom(helper.make_graph([], "algo", [], [], [ext("algo_w")]))
    found = {(t.name, t.where) for t in external_tensors(model.SerializeToString())}
    assert found == {
        ("entry_only", "graph.initializer"),
        ("sparse_values", "graph.sparse_initializer"),
        ("in_fn", "functions.node.attribute.tensor"),
        ("init_w", "training_info.graph.initializer"),
        ("algo_w", "training_info.graph.initializer"),
    }


def test_missing_file_and_bad_manifest_are_reported(stack: Path) -> None:
    (stack / "policy.onnx").unlink()
    [issue] = verify_stack(stack).issues
    assert (issue.file, issue.field, issue.found) == ("policy.onnx", "file", "no such file")
    m = json.loads((stack / MANIFEST_NAME).read_text())
    m["ood"]["threshold"] = -1.0
    (stack / MANIFEST_NAME).write_text(json.dumps(m))
    [issue] = verify_stack(stack).issues
    assert issue.file == MANIFEST_NAME and "ood.threshold" in issue.field
    with pytest.raises(ManifestError, match="ood.threshold"):
        load_stack(stack)
    with pytest.raises(StackNotFoundError):
        load_stack(stack / "nope")


def test_model_inputs_are_checked(fresh_stack: Path) -> None:
    s = load_stack(fresh_stack)
    with pytest.raises(ModelInputError, match="points"):
        s.encode(np.zeros((1, 100, 3)))
    with pytest.raises(ModelInputError, match="NaN"):
        s.reward(np.full(256, np.nan), np.zeros((3, 3)))
    with pytest.raises(ModelInputError, match="eef"):
        s.policy(np.zeros(256), np.zeros((3, 4)))
    with pytest.raises(ModelInputError, match="latent"):
        s.policy(np.zeros((2, 256)), np.zeros((3, 3)))


def test_cli_verify_passes_and_fails_naming_the_file(stack: Path) -> None:
    runner = CliRunner()
    ok = runner.invoke(app, ["models", "verify", str(stack)])
    assert ok.exit_code == 0, ok.output
    assert "verified: OK" in ok.output
    # what the gate is: this stack's threshold is a placeholder (no calibration) — a real cell refuses it
    assert "ood gate: threshold" in ok.output and "UNCALIBRATED" in ok.output and "a real cell refuses it" in ok.output
    shipped = runner.invoke(app, ["models", "verify", "--no-run"])
    assert shipped.exit_code == 0 and "calibrated on 500 in-distribution clouds" in shipped.output, shipped.output
    path = stack / "policy.onnx"
    data = bytearray(path.read_bytes())
    data[-10] ^= 0xFF
    path.write_bytes(bytes(data))
    bad = runner.invoke(app, ["models", "verify", str(stack), "--json"])
    assert bad.exit_code == 1
    assert "policy.onnx: sha256" in bad.output
    missing = runner.invoke(app, ["models", "verify", str(stack / "absent")])
    assert missing.exit_code == 1 and "no model stack folder" in missing.output


def test_cli_verify_default_stack_missing_is_a_clear_error() -> None:
    from models.stack import DEFAULT_STACK_DIR

    result = CliRunner().invoke(app, ["models", "verify"])
    if DEFAULT_STACK_DIR.is_dir():  # once the default stack ships, it must verify
        assert result.exit_code == 0, result.output
    else:
        assert result.exit_code == 1 and "default stack does not exist yet" in result.output


def test_runtime_path_never_imports_torch(fresh_stack: Path) -> None:
    code = (
        "import sys\n"
        "import models, models.manifest, models.stack, models.verify, models.ood, runtime.cli.models\n"
        f"r = models.verify_stack({str(fresh_stack)!r})\n"
        f"s = models.load_stack({str(fresh_stack)!r})\n"
        "assert r.ok\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('torch', 'onnx'))\n"
        "print('IMPORTED', bad)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert "IMPORTED []" in out.stdout


@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=200))
def test_property_external_tensors_of_any_bytes_returns_or_raises_the_wire_error(data: bytes) -> None:
    from models.errors import ModelWireError
    from models.onnx_wire import external_tensors

    try:
        found = external_tensors(data)
    except ModelWireError as e:
        assert "protobuf" in str(e) or "nested" in str(e)
    else:
        assert isinstance(found, tuple)
