"""The operator console: a viser web app that is a Zenoh client of one rig at a time.

Everyone who opens the page sees the same leg, plots, status and events (the global
GUI). Operators also get the controls, built per browser: every browser on the
default 127.0.0.1 binding, and on any other interface only a browser that entered the
operator PIN. A browser without controls has nothing to send, and every control
callback checks its client anyway, so a hand-made websocket client gets nowhere.

The console is one view: an operator's "Rig" dropdown (console/rig_list.py) re-targets
it, for every browser, at another rig whose liveliness token is on the bus, a live
server's or a replay's. A replay (`Status.replay` set) gets the "Replay" folder
(console/replay_panel.py) instead of the live rig's buttons. What is drawn is the rig's
own: the leg's geometry and the plots from its description (biartic/<rig>/description;
the nominal rig's for a rig without one), the parameters' controls from its status, the
"Identify" folder's experiments (console/identify_panel.py) from its description too.
The rig's type (contract/rig_types.py) picks the scene: a test robot's description (kind
`testrobot`) gets the robot (console/robot_scene.py), any other the bypass rig's leg
(console/leg_scene.py); a rig without a description is drawn as its type's nominal rig,
the type as its status says it.

E-STOP never waits behind a slider: viser sends a panel's GUI input through one 50 ms
throttle that keeps only the latest message, so the E-STOP button lives in a panel of
its own (its own throttle), the command palette's hotkey (Escape) is sent unthrottled,
and the console retries the server's estop until the server reports `estop`, showing
"E-STOP requested" meanwhile. It goes on the server's own biartic/<rig>/estop key, which a
lab's access control opens to every authenticated client, so the same E-STOP works from
an operator's console and an observer's.

On a lab network (console/https_proxy.py) the page is served over HTTPS by a proxy in
front of viser, which then listens on 127.0.0.1 only; beyond loopback without a
certificate the console refuses to start. The PIN box, its attempt limit, the unlock
tokens that survive a reload and the security events are console/unlock.py's. A console
whose lab file holds an observer's certificate (RigClient.observer) can only watch and
E-STOP on the bus: every browser, loopback's too, gets console/observer_view.py's note
and E-STOP, and none the PIN box or the controls.
Dataflow position: the console process, between the bus and the browsers.
"""

from __future__ import annotations

import ssl
import tempfile
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import viser

from console.https_proxy import ConsoleProxy, TlsFiles, cookie_name, serving, tls_context
from console.identify_panel import ExperimentWatch, IdentifyPanel, IdentifyView
from console.leg_scene import LegScene, side_view
from console.observer_view import ObserverView
from console.operator_controls import OperatorControls
from console.pin_guard import PinGuard
from console.plots import Plots
from console.replay_panel import ReplayPanel
from console.rig_client import RigClient
from console.rig_list import LiveRigs, RigPicker, rig_choices
from console.robot_scene import RobotScene
from console.status_view import details_markdown, events_markdown, status_html, status_view
from console.unlock import OperatorUnlock
from console.unlock_tokens import DEFAULT_LIFETIME_S, UnlockTokens
from console.viser_events import install as install_loop_safe_events
from contract.bus import DEFAULT_ENDPOINT, DEFAULT_RIG, check_rig_name
from contract.description import RIG_TYPE as BYPASS
from contract.description import RigDescription
from contract.messages import RecorderStatus, Status, TelemetrySample
from contract.testrobot import RIG_TYPE as TESTROBOT
from contract.testrobot import RobotGeometry, RobotSample, robot_plot_groups

install_loop_safe_events()  # before any viser server: see console/viser_events.py

LOOPBACK_HOSTS = frozenset({"127.0.0.1", "localhost", "::1"})
"""The console's own addresses, where every browser is an operator; any other address,
127.0.0.2 too, asks for the PIN (https_proxy.is_loopback says where HTTPS is needed)."""
_SCENE_PERIOD_S = 1.0 / 25.0
_RECORDER_STALE_S = 2.0
"""No recorder status for this long: no recorder is running for this rig."""
_STATUS_PERIOD_S = 0.2
_ESTOP_RETRY_S = 0.05
_NO_SWITCH_STATES = frozenset({"running", "stopping"})
"""A live rig in these states keeps the console: stop it before looking elsewhere."""


@dataclass(frozen=True, slots=True)
class ConsoleOptions:
    rig: str = DEFAULT_RIG
    connect: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    zenoh_config_file: Path | None = None
    """A lab's Zenoh configuration (operator.json5, observer.json5) instead of `connect`."""
    host: str = "127.0.0.1"
    port: int = 8080
    operator_pin: str | None = None
    window_s: float = 5.0
    console_id: str = field(default_factory=lambda: f"console-{uuid.uuid4().hex[:8]}")
    tls: TlsFiles | None = None
    tls_asked: bool = False
    """The certificate was named on the command line: HTTPS on loopback too."""
    insecure_http: bool = False
    """Beyond loopback without a certificate: serve the PIN in clear text anyway."""
    unlock_token_lifetime_s: float = DEFAULT_LIFETIME_S

    @property
    def local_only(self) -> bool:
        return self.host in LOOPBACK_HOSTS


@dataclass(frozen=True, slots=True)
class Operator:
    """What one operator's browser got: the controls, the replay folder, the rig picker,
    the experiments."""

    controls: OperatorControls
    replay: ReplayPanel
    picker: RigPicker
    identify: IdentifyPanel


class Console:
    def __init__(
        self, options: ConsoleOptions, clock: Callable[[], float] = time.monotonic
    ) -> None:
        """ConsoleServingError (before anything starts) when the page cannot be served as
        asked; `clock` times the PIN's waits and the unlock tokens."""
        self.options = options
        self.serving = serving(
            options.host, options.tls, options.insecure_http, tls_asked=options.tls_asked
        )
        context = None if self.serving.tls is None else tls_context(self.serving.tls)
        self.rig = RigClient(
            options.rig,
            options.connect,
            options.console_id,
            options.window_s,
            options.zenoh_config_file,
        )
        self.live_rigs = LiveRigs(self.rig.session)
        proxied = self.serving.proxied
        self.server = viser.ViserServer(
            host="127.0.0.1" if proxied else options.host,
            port=0 if proxied else options.port,
            verbose=False,
        )
        self.tokens = UnlockTokens(options.unlock_token_lifetime_s, clock) if proxied else None
        """Unlock tokens, behind the proxy only: its cookie carries them across a reload."""
        self.proxy = None if self.tokens is None else self._start_proxy(self.tokens, context)
        self.unlock = self._unlocker(clock)
        gui = self.server.gui
        gui.configure_theme(show_share_button=False, control_width="large")
        gui.main_panel.dock_right()
        gui.main_panel.set_width(400)
        first = status_html(status_view(None, False, float("inf"), False))
        self.status_block = gui.add_html(first, order=0)
        self.details = gui.add_markdown("waiting for the server…", order=1)
        self.events = gui.add_markdown("*no events yet*", order=20)
        self.plots_panel = gui.add_panel()
        plots_tab = self.plots_panel.add_tab("Live plots")
        self.plots = Plots(gui, plots_tab, self.rig.window, options.window_s)
        self.plots_panel.dock_left()
        self.plots_panel.set_width(560)
        self._nominal = nominal_descriptions()
        self.description = self._nominal[BYPASS]
        """What the scene and the plots are drawn for: the rig's, or its type's nominal rig's."""
        self.scene: LegScene | RobotScene = LegScene(self.server.scene, self.description.geometry)
        """The bypass rig's leg, or the test robot: what the description's kind asks for."""
        figures = Path(tempfile.mkdtemp(prefix="biartic-console-"))
        self.experiments = ExperimentWatch(self.rig.capture, figures)
        """The experiments' progress and fits, for every operator's "Identify" folder."""
        self.operators: dict[int, Operator] = {}
        self.observers: dict[int, ObserverView] = {}
        """Each browser's note and E-STOP, on a console with an observer's certificate."""
        self._lock = threading.Lock()
        self._switch_lock = threading.Lock()
        self.estop_requested = False
        self._estop_wake = threading.Event()
        self._stop = threading.Event()
        self._last_html = ""
        self._last_details = ""
        self._last_events = ""
        self._next_status_s = 0.0
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)

    def _start_proxy(self, tokens: UnlockTokens, context: ssl.SSLContext | None) -> ConsoleProxy:
        """The page's HTTPS (or --insecure-http) proxy on the asked address, before viser."""
        options = self.options
        proxy = ConsoleProxy(
            options.host, options.port, self.server.get_port(), context, tokens.redeem
        )
        try:
            proxy.start()
        except OSError:  # the address is taken or not this machine's: nothing stays open
            self.server.stop()
            self.live_rigs.close()
            self.rig.close()
            raise
        return proxy

    def _unlocker(self, clock: Callable[[], float]) -> OperatorUnlock | None:
        """The PIN box's logic, for an operator's console with a PIN (no PIN unlocks
        what an observer's certificate may not send)."""
        options = self.options
        if options.operator_pin is None or self.rig.observer:
            return None
        proxy = self.proxy
        return OperatorUnlock(
            self.server,
            PinGuard(options.operator_pin, clock),
            self._grant,
            self.rig.publish_security,
            f"console/{options.console_id}",
            tokens=self.tokens,
            proxy_key=None if proxy is None else proxy.key,
            cookie=None if proxy is None else cookie_name(proxy.port),
        )

    @property
    def url(self) -> str:
        port = self.options.port if self.proxy is None else self.proxy.port
        return f"{self.serving.scheme}://{self.options.host}:{port}"

    # browsers ---------------------------------------------------------------------------

    def _on_connect(self, client: viser.ClientHandle) -> None:
        side_view(client)
        if self.rig.observer:
            view = ObserverView(client, self._request_estop)
            with self._lock:
                self.observers[client.client_id] = view
        elif self.options.local_only:
            self._grant(client)
        elif self.unlock is None:
            client.gui.add_markdown(
                "**Observer.** This console has no operator PIN, so control is only "
                "possible from a browser on the console's own machine.",
                order=-10,
            )
        else:
            self.unlock.on_connect(client)

    def _grant(self, client: viser.ClientHandle) -> None:
        operator = Operator(
            OperatorControls(client, self.rig, self._request_estop, self.is_operator),
            ReplayPanel(client, self.rig, self.is_operator),
            RigPicker(client, self.rig.rig, self.switch_rig, self.is_operator),
            IdentifyPanel(client, self.rig, self.is_operator),
        )
        with self._lock:
            self.operators[client.client_id] = operator
        # shown by the refresh loop, at its next frame: only that thread shows operators
        # (viser's folders take one `with` at a time, and a client's callback must not wait)
        self._next_status_s = 0.0

    def is_operator(self, client_id: int | None) -> bool:
        with self._lock:
            return client_id is not None and client_id in self.operators

    def _on_disconnect(self, client: viser.ClientHandle) -> None:
        with self._lock:
            self.operators.pop(client.client_id, None)
            self.observers.pop(client.client_id, None)

    def _all_operators(self) -> list[Operator]:
        with self._lock:
            return list(self.operators.values())

    # the rig ----------------------------------------------------------------------------

    def switch_rig(self, rig: str, client_id: int | None) -> str:
        """Follow `rig` in every browser; the reason why not, or empty when done."""
        if not self.is_operator(client_id):
            return "only an operator switches the rig"
        try:
            check_rig_name(rig)
        except ValueError as error:
            return str(error)
        with self._switch_lock:
            current, status = self.rig.rig, self.rig.status
            if self.estop_requested:
                return f"E-STOP of rig {current} is not confirmed yet: the console stays on it"
            if status is not None and status.replay is None and status.state in _NO_SWITCH_STATES:
                return f"rig {current} is {status.state}: stop it before switching"
            for operator in self._all_operators():
                operator.controls.forget_pending()
                operator.replay.forget_pending()
                operator.identify.forget_pending()
            self.rig.switch(rig)
        self._next_status_s = 0.0  # every browser shows the new rig at the next frame
        return ""

    # E-STOP -----------------------------------------------------------------------------

    def _request_estop(self) -> None:
        """From any operator's (or, with an observer's certificate, any browser's) button
        or hotkey: latch the request, wake the sender."""
        self.estop_requested = True
        self._estop_wake.set()

    def _estop_loop(self) -> None:
        """Send E-STOP on the server's estop key until the server reports it; a lost reply
        or a restart just retries. A replay answers no estop and has no drives to stop:
        after one try the request ends, and every browser with an E-STOP reads why."""
        while not self._stop.is_set():
            self._estop_wake.wait(0.5)
            if not self.estop_requested:
                self._estop_wake.clear()
                continue
            reply = self.rig.estop()
            status = self.rig.status
            if (reply is not None and reply.state == "estop") or (
                status is not None and status.state == "estop"
            ):
                self._end_estop("")
            elif status is not None and status.replay is not None:
                self._end_estop(
                    f"E-STOP: rig {status.rig!r} is a replay of {status.replay.file}, not a "
                    "live rig: it has no drives to stop"
                )
            else:
                time.sleep(_ESTOP_RETRY_S)

    def _end_estop(self, problem: str) -> None:
        """The request is done (the rig is in estop) or cannot be (`problem` says why)."""
        self.estop_requested = False
        self._estop_wake.clear()
        if not problem:
            return
        with self._lock:
            observers = list(self.observers.values())
        for operator in self._all_operators():
            operator.controls.show_error(problem)
        for observer in observers:
            observer.show_error(problem)

    # refresh ----------------------------------------------------------------------------

    def run(self) -> None:
        """Serve until `stop()`: the scene at 25 Hz, plots and status a few times a second."""
        threading.Thread(target=self._estop_loop, daemon=True, name="estop").start()
        last = time.monotonic()
        while not self._stop.wait(_SCENE_PERIOD_S):
            now = time.monotonic()
            self._follow_description(self.rig.description, self.rig.rig_type)
            latest = self.rig.latest
            status = self.rig.status
            scene = self.scene
            # one group of messages per frame: the browsers apply it at once, and viser's
            # event loop wakes once instead of for each of the leg's twenty updates
            with self.server.atomic():
                # a sample of another type than the scene's (the type just changed) waits
                if isinstance(scene, LegScene) and isinstance(latest, TelemetrySample):
                    scene.update(latest, _gait_speed_m_s(status), now - last)
                elif isinstance(scene, RobotScene) and isinstance(latest, RobotSample):
                    scene.update(latest, now - last)
                self.plots.refresh(now)
            last = now
            if now >= self._next_status_s:
                self._next_status_s = now + _STATUS_PERIOD_S
                self._refresh_status(status)

    def _follow_description(self, described: RigDescription | None, rig_type: str) -> None:
        """Draw the rig as it describes itself; a rig without a description as its type's
        nominal rig (the bypass rig's for a type the console does not draw)."""
        nominal = self._nominal.get(rig_type, self._nominal[BYPASS])
        description = nominal if described is None else described
        if description is self.description:
            return
        self.description = description
        with self.server.atomic():
            self._draw(description)
            self.plots.show(description.plots)

    def _draw(self, description: RigDescription) -> None:
        """The scene of the description's kind, with its geometry; another kind's goes."""
        scene = self.scene
        if description.kind == TESTROBOT:
            robot = RobotGeometry() if description.robot is None else description.robot
            if isinstance(scene, RobotScene):
                scene.set_geometry(robot)
            else:
                scene.remove()
                self.scene = RobotScene(self.server.scene, robot)
        elif isinstance(scene, LegScene):
            scene.set_geometry(description.geometry)
        else:
            scene.remove()
            self.scene = LegScene(self.server.scene, description.geometry)

    def _refresh_status(self, status: Status | None) -> None:
        view = status_view(
            status,
            self.rig.server_alive,
            self.rig.telemetry_age_s(),
            self.estop_requested,
            self.rig.linked(),
        )
        block = status_html(view)
        if block != self._last_html:
            self.status_block.content = block
            self._last_html = block
        recorder = self._recorder()
        details = details_markdown(status, self.rig.latest, recorder, self.rig.rig)
        if details != self._last_details:
            self.details.content = details
            self._last_details = details
        events = events_markdown(list(self.rig.events))
        if events != self._last_events:
            self.events.content = events
            self._last_events = events
        identify = self.experiments.update(status)
        for operator in self._all_operators():
            self._show_operator(operator, status, recorder, identify)

    def _recorder(self) -> RecorderStatus | None:
        return self.rig.recorder if self.rig.recorder_age_s() < _RECORDER_STALE_S else None

    def _show_operator(
        self,
        operator: Operator,
        status: Status | None,
        recorder: RecorderStatus | None,
        identify: IdentifyView,
    ) -> None:
        """In the refresh loop's thread only (`_grant` asks it for a refresh)."""
        operator.picker.show(rig_choices(self.live_rigs.names(), self.rig.rig), self.rig.rig)
        operator.replay.show(None if status is None else status.replay)
        if status is not None:
            operator.controls.show_live(status.replay is None)
            operator.controls.show_server_values(status)
        operator.controls.show_recorder(recorder)
        operator.identify.show_folder(self.rig.rig_type == BYPASS)
        operator.identify.show(identify, self.description.experiments)

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        """Everything stops; every unlock token is revoked with the process."""
        self._stop.set()
        if self.tokens is not None:
            self.tokens.revoke_all()
        if self.proxy is not None:
            self.proxy.stop()
        self.server.stop()
        self.live_rigs.close()
        self.rig.close()
        self.experiments.close()


def nominal_descriptions() -> dict[str, RigDescription]:
    """What a rig of each type the console draws looks like until (or unless) it says:
    the contract's defaults, the test robot's with Table 1's geometry and its plots."""
    robot = RigDescription(rig_type=TESTROBOT, robot=RobotGeometry(), plots=robot_plot_groups())
    return {BYPASS: RigDescription(), TESTROBOT: robot}


def _gait_speed_m_s(status: Status | None) -> float:
    """The treadmill's speed for the leg; 1 m/s when unknown (a replay of a bare file)."""
    info = None if status is None else status.params.get("gait_speed_m_s")
    return 1.0 if info is None else info.value
