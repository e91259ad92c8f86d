"""The operator base (props -> frozen dataclass, one-line errors) and the install operator
(driven with a stand-in for pip: pip never runs in tests)."""
import dataclasses
import sys

import bpy
import pytest

from idol_blender import deps
from idol_blender.errors import AddonError, one_line
from idol_blender.operators.base import IDOLOperator
from test_deps import FAKE_PIP


@dataclasses.dataclass(frozen=True)
class ProbeSettings:
    photo: str
    count: int
    offset: tuple
    mode: str


seen: list = []


class IDOL_OT_test_probe(IDOLOperator, bpy.types.Operator):
    bl_idname = "idol.test_probe"
    bl_label = "Probe"
    settings_type = ProbeSettings

    photo: bpy.props.StringProperty(subtype='FILE_PATH', default="/tmp/photo.png")
    count: bpy.props.IntProperty(default=3)
    offset: bpy.props.FloatVectorProperty(size=3, default=(1.0, 2.0, 3.0))
    mode: bpy.props.EnumProperty(items=[('OK', "ok", ""), ('EXPECTED', "expected", ""),
                                        ('CORE', "core", ""), ('BUG', "bug", "")])

    def run(self, context, settings):
        seen.append(settings)
        if settings.mode == 'EXPECTED':
            raise AddonError("The photo has no person in it.\n(an IdolError: always one line)")
        if settings.mode == 'CORE':
            from idol_core.errors import DetectionError
            raise DetectionError("no usable person")
        if settings.mode == 'BUG':
            {}["missing key"]
        return {'FINISHED'}


@pytest.fixture
def probe(factory_scene):
    bpy.utils.register_class(IDOL_OT_test_probe)
    seen.clear()
    yield
    bpy.utils.unregister_class(IDOL_OT_test_probe)


def test_to_settings_makes_a_frozen_plain_dataclass(probe):
    assert bpy.ops.idol.test_probe(count=7) == {'FINISHED'}
    s = seen[-1]
    assert s == ProbeSettings("/tmp/photo.png", 7, (1.0, 2.0, 3.0), "OK")
    assert type(s.offset) is tuple
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.count = 1


def test_expected_error_is_one_line_report_and_cancel(probe):
    with pytest.raises(RuntimeError) as info:
        bpy.ops.idol.test_probe(mode='EXPECTED')
    assert str(info.value).strip() == "Error: The photo has no person in it. (an IdolError: always one line)"


def test_idol_core_errors_are_expected_too(probe):
    with pytest.raises(RuntimeError) as info:
        bpy.ops.idol.test_probe(mode='CORE')
    assert str(info.value).strip() == "Error: no usable person"


def test_unexpected_error_is_one_line_not_a_traceback(probe, caplog):
    with pytest.raises(RuntimeError) as info:
        bpy.ops.idol.test_probe(mode='BUG')
    msg = str(info.value).strip()
    assert msg.startswith("Error: Unexpected error (KeyError)") and "\n" not in msg
    assert "Traceback" not in msg
    assert any(r.exc_info for r in caplog.records), "the traceback goes to the log"


def test_one_line():
    assert one_line(ValueError("a\n b")) == "a"
    assert one_line(ValueError("")) == "ValueError"
    assert len(one_line(ValueError("x" * 1000))) == 240


# --------------------------------------------------------------------------- install

class RecordingJob(deps.PipJob):
    """Runs the stand-in script instead of the command it is given; remembers that command."""
    commands: list = []
    mode = "ok"

    def __init__(self, cmds, *, expected, **kw):
        RecordingJob.commands.append([list(c) for c in cmds])
        super().__init__([[sys.executable, "-c", FAKE_PIP, self.mode]], expected=expected, **kw)


@pytest.fixture
def recording_job(monkeypatch):
    RecordingJob.commands = []
    RecordingJob.mode = "ok"
    monkeypatch.setattr(deps, "PipJob", RecordingJob)
    yield RecordingJob
    deps.cancel_job()
    deps.last_result = ""


def test_install_refuses_when_online_access_is_off(addon, recording_job):
    assert bpy.app.online_access is False  # the bpy module's default, and this test's premise
    with pytest.raises(RuntimeError, match="Online access is off"):
        bpy.ops.idol.install_dependencies()
    assert recording_job.commands == []


def test_install_runs_pip_command_into_private_folder(addon, prefs, recording_job):
    prefs.pip_extra_args = "--no-index --find-links /wheels"   # offline: allowed without online access
    assert bpy.ops.idol.install_dependencies() == {'FINISHED'}  # background mode: waits for the job
    (runs,) = recording_job.commands
    cmd = runs[-1]   # (Linux: the CPU build of torch alone comes first, from its own index)
    target = deps.private_site_dir()
    assert cmd[:5] == [sys.executable, "-I", "-m", "pip", "install"]
    assert cmd[cmd.index("--target") + 1] == str(target)
    # the lock for this Python, less what is importable outside the private folder (OpenImageIO)
    choice = deps.lock_choice()
    lines, _ = deps.install_lines(choice, target)
    rest = [ln for ln in lines if ln not in deps.cpu_index_lines(lines, prefs.use_pytorch_cpu_index)]
    assert cmd[cmd.index("-r") + 1] == str(deps.install_requirements(choice, target, rest))
    assert "--no-deps" in cmd
    assert cmd[-3:] == ["--no-index", "--find-links", "/wheels"]
    assert str(target) in sys.path and target.is_dir()
    assert deps.last_result.startswith("Installed")
    assert deps.current_job() is None


def test_install_failure_is_one_line(addon, prefs, recording_job):
    prefs.pip_extra_args = "--no-index"
    recording_job.mode = "fail"
    with pytest.raises(RuntimeError) as info:
        bpy.ops.idol.install_dependencies()
    msg = str(info.value).strip()
    assert msg.startswith("Error: pip failed (exit 1): ERROR: No matching distribution") and "\n" not in msg
    assert deps.last_result.startswith("pip failed")


def test_check_and_copy_operators(addon):
    assert bpy.ops.idol.check_dependencies() == {'FINISHED'}
    assert bpy.ops.idol.copy_pip_command() == {'FINISHED'}
    assert bpy.ops.idol.cancel_dependency_install.poll() is False  # nothing running


class ModalHarness:
    """Stands in for the operator instance so its modal() can be stepped without an event
    loop (the bpy module is always in background mode)."""
    expected_errors = ()
    guarded = IDOLOperator.guarded

    def __init__(self, job, context):
        from idol_blender.operators.dependencies import IDOL_OT_install_dependencies as op
        self._op = op
        self._job = job
        self._target = deps.private_site_dir(create=True)
        self._timer = context.window_manager.event_timer_add(10.0, window=context.window)
        self.reports = []

    def report(self, kind, message):
        self.reports.append((set(kind), message))

    def _finish(self, context, status):
        return self._op._finish(self, context, status)

    def step(self, context, event_type, value="NOTHING"):
        event = type("Event", (), {"type": event_type, "value": value})()
        return self._op.modal(self, context, event)


def _wait_until(predicate, timeout=10.0):
    import time
    deadline = time.monotonic() + timeout
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.02)


def test_modal_polls_until_done(addon):
    job = deps.start_job([[sys.executable, "-c", FAKE_PIP, "ok"]], expected=2)
    harness = ModalHarness(job, bpy.context)
    assert harness.step(bpy.context, 'MOUSEMOVE') == {'PASS_THROUGH'}
    _wait_until(lambda: not job.poll().running)
    assert harness.step(bpy.context, 'TIMER') == {'FINISHED'}
    assert harness.reports == [({'INFO'}, "IDOL dependencies installed")]
    assert deps.current_job() is None


def test_modal_escape_cancels(addon):
    job = deps.start_job([[sys.executable, "-c", FAKE_PIP, "hang"]], expected=2)
    harness = ModalHarness(job, bpy.context)
    assert harness.step(bpy.context, 'TIMER') == {'RUNNING_MODAL'}
    assert bpy.ops.idol.install_dependencies.poll() is False, "one install at a time"
    assert harness.step(bpy.context, 'ESC', 'PRESS') == {'CANCELLED'}
    assert harness.reports == [({'WARNING'}, "Dependency install cancelled")]
    assert deps.current_job() is None and not job.poll().running


def test_one_error_hierarchy(probe):
    """The add-on's error is idol_core's: one except clause, one report path for both."""
    from idol_core.errors import IdolError

    assert issubclass(AddonError, IdolError) and AddonError("a\n  b").args == ("a b",)
