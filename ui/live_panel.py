"""The live app's panel: playback, what is shown, the measurements table, the fit's quality and
rates, the session's export and the herd; each widget wired to the :class:`goatlab.ui.live.LiveApp`."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import viser

from goatlab.fit.result import RGBDFit
from goatlab.fit.sequence import FrameOutcome, aggregate_measurements, session_text
from goatlab.ui.overlays import measurement_table

if TYPE_CHECKING:
    from goatlab.ui.live import LiveApp


class LivePanel:
    """The live app's widgets (shared by every browser) and the texts they show."""

    def __init__(self, app: LiveApp, herd: Path | None) -> None:
        self.app = app
        gui, safe = app.server.gui, app.safe
        self.source = gui.add_markdown("Opening the source...")
        with gui.add_folder("Playback"):
            self.play = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
            self.pause = gui.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE, disabled=True)
            step = gui.add_button("Step", icon=viser.Icon.PLAYER_TRACK_NEXT, hint="fit the next frame, then pause")
            restart = gui.add_button("Restart", icon=viser.Icon.REFRESH, hint="from the first frame, a new median")
        with gui.add_folder("Show"):
            self.show_points = gui.add_checkbox("Point cloud", True)
            self.crop = gui.add_checkbox("Only around the goat", True, hint="hide the points far from the last fit")
            self.show_mesh = gui.add_checkbox("Fitted goat", True)
            self.show_measures = gui.add_checkbox("Measurements", True)
        with gui.add_folder("Measurements (cm)"):
            self.measurements = gui.add_markdown("No frame fitted yet.")
        with gui.add_folder("Fit"):
            self.quality = gui.add_markdown("")
        with gui.add_folder("Export"):
            export_csv = gui.add_button("Download CSV", icon=viser.Icon.DOWNLOAD,
                                        hint="the running estimate with its sd, and every frame's values")  # fmt: skip
            export_json = gui.add_button("Download JSON", icon=viser.Icon.DOWNLOAD, hint="the same as JSON")
            gui.add_markdown(f"Also written to `{app.export}` at each new estimate and at the end." if app.export
                             else "`--export FILE` (.csv or .json) also writes it at each new estimate.")  # fmt: skip
        with gui.add_folder("Herd"):
            self.goat_id = gui.add_text("Goat ID", "", hint="the ear tag of the goat in view")
            self.save = gui.add_button("Save to herd", icon=viser.Icon.DEVICE_FLOPPY, disabled=herd is None,
                                       hint=f"record the running median in {herd}" if herd else "start with --herd DB")  # fmt: skip
            self.herd_note = gui.add_markdown("" if herd else "*Save to herd is off: no herd file was given. "
                                              "Start the app with `--herd HERD.sqlite` (created if new) to "
                                              "record goats in it.*")  # fmt: skip
        self.messages = gui.add_markdown("")
        self.save.on_click(safe(lambda _: app.save_to_herd()))
        export_csv.on_click(safe(lambda event: self.download(event.client, ".csv")))
        export_json.on_click(safe(lambda event: self.download(event.client, ".json")))

        self.play.on_click(safe(lambda _: app.set_playing(True)))
        self.pause.on_click(safe(lambda _: app.set_playing(False)))
        step.on_click(safe(lambda _: app.step()))
        restart.on_click(safe(lambda _: app.restart()))
        scene = app.scene
        self.crop.on_update(safe(lambda _: scene.frame is not None and app.show_points(scene.frame)))
        for box, node in ((self.show_points, "points"), (self.show_mesh, "fit"), (self.show_measures, "measures")):
            box.on_update(safe(lambda _, box=box, node=node: scene.show(node, box.value)))

    def download(self, client: viser.ClientHandle | None, suffix: str) -> str:
        """Send the session's measurements to the browser that asked, as a ``.csv`` or ``.json`` file.

        Returns:
            The file's text.
        """
        text = session_text(self.app.session(), suffix)
        if client is not None:
            client.send_file_download(f"goatlab_live_session{suffix}", text.encode("utf-8"))
        self.messages.content = f"Session exported as {suffix[1:].upper()} ({len(self.app.rows)} frames)."
        return text

    def buttons(self) -> None:
        """Play and Pause as the player is: the one that would change nothing is off."""
        self.play.disabled = self.app.player.playing
        self.pause.disabled = not self.app.player.playing

    def show_quality(self, outcome: FrameOutcome, fit: RGBDFit) -> None:
        """The fit's quality flag, chamfer, how it started, and the rates of fits and drawn frames."""
        app = self.app
        flag = fit.quality["flag"]
        seconds, drawn, done = app.seconds, app.drawn, app.finished
        fit_rate = (f"**{(len(done) - 1) / (done[-1] - done[0]):.1f} fits/s**" if len(done) > 1 and done[-1] > done[0]
                    else "fits/s: after two fits")  # fmt: skip
        frame_rate = (f"{(len(drawn) - 1) / (drawn[-1] - drawn[0]):.2f} frames/s drawn"
                      if len(drawn) > 1 and drawn[-1] > drawn[0] else "frame rate: after two frames")  # fmt: skip
        reasons = "; ".join(fit.quality["reasons"])
        sensor = app.sensor
        arrivals = ("every frame fitted" if sensor is None else
                    f"sensor {sensor.sensor_fps:.1f} frames/s · **{sensor.dropped} dropped**")  # fmt: skip
        start = {"tracked": "tracked", "recovered": "recovered from the last good pose"}.get(outcome.start, "cold fit")
        seams = app.seams
        loop = (f" · pass {app.passes}, where it starts again: {seams['recovered']} recovered, {seams['cold']} cold"
                if app.passes > 1 else "")  # fmt: skip
        self.quality.content = self.views_text(fit) + (
            f"**Quality: {flag}**" + (f" ({reasons})" if reasons else "") + "  \n"
            f"chamfer {fit.metrics['chamfer']:.1f} mm · {start} · "
            f"{fit.timings_s['total']:.3f} s  \n{fit_rate} (last {len(done)}; fit time alone "
            f"{len(seconds) / sum(seconds):.1f}/s) · **{frame_rate}**  \n{arrivals}  \n"
            f"{app.outcomes} frames ({app.starts['tracked']} tracked, {app.starts['recovered']} recovered, "
            f"{app.starts['cold']} cold), {len(app.fits)} in the median{loop}"
        )

    def views_text(self, fit: RGBDFit) -> str:
        """A rig's fit: the cameras it used, those missing and why, and how often each was missing
        since the last (re)start (empty for one camera's fit)."""
        if fit.rig is None:
            return ""
        missing = fit.rig["missing"]
        now = "; ".join(f"**{cam} missing** ({why})" for cam, why in missing.items()) or "none missing"
        counts = self.app.missing
        so_far = ", ".join(f"{cam} missing from {n} of {self.app.rig_fits}" for cam, n in counts.items() if n)
        return (f"**Cameras:** {', '.join(fit.rig['cameras'])}; {now}  \n"
                + (f"{so_far} fits  \n" if so_far else ""))

    def show_measurements(self, name: str, fit: RGBDFit) -> None:
        """The measurements table: this frame's, the running median's, the one shape's."""
        app = self.app
        columns = {"this frame": fit.measurements.as_dict()}
        std: dict[str, dict[str, float]] = {}
        note = f"This frame: {name}. No good fit yet, so no running value."
        if app.fits:
            agg = aggregate_measurements(list(app.fits))
            columns["median"], std["median"] = agg.values, agg.std
            note = (f"This frame: {name}. Median of {agg.frames_used} frame{'s' * (agg.frames_used != 1)} "
                    "± its standard error (outliers left out per measure).")  # fmt: skip
        shape = app.refiner.shape
        if shape is not None:  # one shape fitted to the keyframes so far
            columns["one shape"] = shape.measurements.as_dict()
            std["one shape"] = shape.std
            state = "**settled**" if app.refiner.settled else "refining"
            note += f" One shape fitted to {len(shape.names)} keyframes ± its std: {state}."
        self.measurements.content = measurement_table(columns, note, std)
