"""A person at `marionette web`, played by headless Chromium through the DevTools protocol (Playwright for
Python, pointed at the system's Chromium: no browser is downloaded).

It starts `marionette web` against a device, opens the page, and draws each demonstration of --demos as
pointer events at the demonstration's recorded times, in real time (--odd-rate: every other demonstration
is delivered at three times its recorded event rate, as a 190 Hz pen would, through the same path). Each
event is dispatched when due and carries its time stamp (`Input.dispatchMouseEvent`'s `timestamp`), so the
page sees the events' times as a browser sees a pen's, however late the driver runs. It answers as the
oracle teacher would, from each demonstration's `concept`: Yes when the robot's guess is named so, No
otherwise, and types the `concept` as the name of a new concept (keys Y/N on even demonstrations, the
buttons on odd ones). With --kill-at K it kills the server (SIGKILL) while demonstration K is being taught:
when its first answer is No, once that answer is journaled (the next question has come), else with the
first question still open, and then once more after the journaled No of the first later demonstration
whose first answer is No (so that both an open question and a journaled judgment are resumed); with
--kill-after-answer K once the first answer of demonstration K is journaled, whatever it was. With
--reject the server rejects (`web --reject`), and the page's "is it a new concept?" is answered as the
oracle would: new when no concept of the memory file is named as the demonstration's concept. After each
kill it starts the server again with --resume, reloads the page, checks that the page is asked about the
same demonstration again, and goes on.

Every wait is bounded (--wait-s): when the page hears nothing, or the server stops, it fails at once saying
what it waited for, the last messages the page got and the end of the server's log. The server is stopped
however the driver ends (and dies with it if the driver is killed).

It writes --out, a JSON object: per demonstration the early guesses seen while it was drawn, the settled
fraction, the time from pen-up to the first question (ms); the Host/Origin checks' answers; and takes a
screenshot (--screenshot) at demonstration --screenshot-at. With --camera the server babbles for new concepts
and performs through hil-sim's plant: per demonstration the report keeps each performance's camera frames
as the page got them and every babbling progress message.
"""

import argparse
import asyncio
import ctypes
import json
import os
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request

from playwright.async_api import TimeoutError as PlaywrightTimeout
from playwright.async_api import async_playwright

CHROMIUM_FLAGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


class SessionFailed(Exception):
    """The browser session cannot go on: what it waited for, and what it saw."""


def die_with_parent():
    """In the server's child process: SIGKILL it when the driver dies (Linux), so that a killed driver
    leaves no server behind."""
    PR_SET_PDEATHSIG = 1
    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)


def log_tail(args, lines=15):
    try:
        with open(args.server_log, errors="replace") as f:
            return "".join(f.readlines()[-lines:])
    except OSError as e:
        return f"(no server log: {e})"


def start_server(args, resume):
    cmd = [
        args.marionette, "web", "--port", args.port, "--memory", args.memory,
        "--listen", "127.0.0.1:0", "--seed", str(args.seed), "--subject", args.subject,
        "--timeout-ms", "2000", "--report-every", str(args.report_every),
    ]
    if args.record:
        cmd += ["--record", args.record]
    if args.camera:
        cmd += ["--camera", args.camera, "--speed", str(args.speed)]
    if args.reject:
        cmd.append("--reject")
    if resume:
        cmd.append("--resume")
    with open(args.server_log, "ab") as log:
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=log, text=True, preexec_fn=die_with_parent)
    deadline = time.time() + 60
    while time.time() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        if "open http://" in line:
            return proc, line.split("open ", 1)[1].split()[0]
    proc.kill()
    proc.wait()
    raise SessionFailed(f"marionette web{' --resume' if resume else ''} did not print its URL "
                        f"(exit {proc.returncode}); its log ends:\n{log_tail(args)}")


def stop_server(server):
    if server is None or server.poll() is not None:
        return
    server.send_signal(signal.SIGINT)
    try:
        server.wait(timeout=20)
    except subprocess.TimeoutExpired:
        server.kill()
        server.wait()


def status_of(url, headers):
    req = urllib.request.Request(url, headers=headers)
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status
    except urllib.error.HTTPError as e:
        return e.code


def origin_checks(url):
    """What the server answers a foreign page: its Origin, its Host, and a WebSocket handshake."""
    host = url.split("/")[2]
    ws = {"Connection": "Upgrade", "Upgrade": "websocket", "Sec-WebSocket-Version": "13",
          "Sec-WebSocket-Key": "dGhlIHNhbXBsZSBub25jZQ=="}
    return {
        "same_origin_page": status_of(url, {"Origin": f"http://{host}"}),
        "foreign_origin_page": status_of(url, {"Origin": "http://evil.example"}),
        "foreign_host_page": status_of(url, {"Host": "evil.example"}),
        "foreign_origin_socket": status_of(url + "ws", {**ws, "Origin": "http://evil.example"}),
        "same_origin_socket": status_of(url + "ws", {**ws, "Origin": f"http://{host}"}),
    }


def events_of(points, rate):
    """The demonstration's points as pointer events: at its recorded times, or `rate` times as many on the
    same path (each recorded point among them)."""
    if rate == 1:
        return [list(p) for p in points]
    out = []
    for a, b in zip(points, points[1:]):
        for k in range(rate):
            f = k / rate
            out.append([a[i] + f * (b[i] - a[i]) for i in range(3)])
    out.append(list(points[-1]))
    return out


class Page:
    def __init__(self, page, cdp, args):
        self.page, self.cdp, self.args, self.seen = page, cdp, args, 0
        self.server = None

    async def failure(self, what):
        """Why waiting for `what` failed: the server's state, the page's connection and last messages, the
        server's log."""
        try:
            conn = await self.page.evaluate("document.getElementById('conn').textContent")
            last = await self.page.evaluate(
                "() => (window.marionetteMessages || []).slice(-6).map(m => JSON.stringify(m).slice(0, 160))")
        except Exception as e:  # the page itself is gone
            conn, last = f"(page unreadable: {e})", []
        server = "running" if self.server.poll() is None else f"exited with {self.server.returncode}"
        return SessionFailed(
            f"{what}: nothing came within {self.args.wait_s} s (server {server}; page {conn!r}); "
            f"the page's last messages:\n  " + "\n  ".join(last) +
            f"\nthe server's log ends:\n{log_tail(self.args)}")

    async def wait_for(self, what, expression, arg):
        """Waits, at most --wait-s and while the server runs, for `expression(arg)` to hold on the page."""
        deadline = time.time() + self.args.wait_s
        while True:
            try:
                await self.page.wait_for_function(expression, arg=arg, timeout=1000, polling=50)
                return
            except PlaywrightTimeout:
                pass
            if self.server.poll() is not None or time.time() > deadline:
                raise await self.failure(what)

    async def messages(self, what):
        """The messages that arrived since the last call (waits for at least one). A session that failed
        on the server's side ends the run with the server's words."""
        await self.wait_for(what, "n => (window.marionetteMessages || []).length > n", self.seen)
        new = await self.page.evaluate("n => window.marionetteMessages.slice(n)", self.seen)
        self.seen += len(new)
        for m in new:
            if m["type"] == "failed":
                raise SessionFailed(f"{what}: the server's session failed: {m['text']}\n"
                                    f"the server's log ends:\n{log_tail(self.args)}")
        return new

    async def wait_phase(self, what, phase):
        await self.wait_for(
            what,
            "p => (window.marionetteMessages || []).filter(m => m.type === 'state').slice(-1)"
            ".some(m => m.phase === p)", phase)

    async def draw(self, events):
        """Dispatches `events` ([x, y, t_ms] in data pixels) at their times from now; returns the wall
        time (s) of the pen-up."""
        box = await self.page.locator("#area").bounding_box()
        k = box["width"] / 320.0
        base = time.time() + 0.05
        t0 = events[0][2]
        sends = []
        for i, (x, y, t) in enumerate(events):
            kind = "mousePressed" if i == 0 else "mouseReleased" if i == len(events) - 1 else "mouseMoved"
            due = base + (t - t0) / 1000.0
            delay = due - time.time()
            if delay > 0:
                await asyncio.sleep(delay)
            msg = {"type": kind, "x": box["x"] + x * k, "y": box["y"] + y * k, "button": "left",
                   "buttons": 0 if kind == "mouseReleased" else 1, "timestamp": due}
            if kind != "mouseMoved":
                msg["clickCount"] = 1
            # Not awaited one by one: each dispatch waits for the renderer, and the next event is due.
            sends.append(asyncio.ensure_future(self.cdp.send("Input.dispatchMouseEvent", msg)))
        await asyncio.gather(*sends)
        return base + (events[-1][2] - t0) / 1000.0


async def answer(page, demo, i, m, mistake=False):
    """Answers as the oracle would; with `mistake`, the wrong answer (a slip of the hand): No for Yes, Yes
    for No, a wrong name."""
    if m["type"] == "guess":
        yes = (m["name"] == demo["concept"]) != mistake
        if i % 2 == 0:
            await page.page.keyboard.press("y" if yes else "n")
        else:
            await page.page.click("#yes" if yes else "#no")
        return "yes" if yes else "no"
    if m["type"] == "ask_new":
        # New when no concept of the memory (its file holds the memory before this demonstration) is named
        # as the demonstration's concept: what the oracle says.
        saved = load_json(page.args.memory)
        concepts = saved["memory"]["concepts"] if saved else []
        new = all(c["name"] != demo["concept"] for c in concepts) != mistake
        if i % 2 == 0:
            await page.page.keyboard.press("y" if new else "n")
        else:
            await page.page.click("#yes" if new else "#no")
        return "new" if new else "not new"
    if m["type"] == "ask_name":
        await page.page.fill("#name", "")
        await page.page.type("#name", demo["concept"] + (" by mistake" if mistake else ""))
        await page.page.keyboard.press("Enter")
        return "name"
    return None


async def run(args):
    demos = [json.loads(line) for line in open(args.demos)]
    report = {"demos": [], "origin": None}
    server = None
    try:
        server, url = start_server(args, resume=False)
        report["origin"] = origin_checks(url)
        async with async_playwright() as p:
            browser = await p.chromium.launch(executable_path=args.chromium, args=CHROMIUM_FLAGS)
            ctx = await browser.new_context(viewport={"width": 1440, "height": 820})
            tab = await ctx.new_page()
            await tab.goto(url)
            page = Page(tab, await ctx.new_cdp_session(tab), args)
            page.server = server
            # "open": kill at --kill-at whatever its first answer; "no": at the next first answer No.
            plan = {"arm": "open"}
            for i, demo in enumerate(demos):
                if i == args.undo_at:
                    report["undo"] = await mistake_undone(args, page, tab, server, i, demo)
                server = await teach_one(args, page, tab, server, i, demo, report, plan)
            await page.wait_phase("the end of the session", "draw")
            if args.recall:
                report["recall"] = await recall_mode(args, page, tab, demos[:args.recall])
            await browser.close()
    finally:
        stop_server(server)
    with open(args.out, "w") as f:
        json.dump(report, f, indent=1)
    print("all demonstrations taught")


def read_bytes(path):
    try:
        with open(path, "rb") as f:
            return f.read()
    except FileNotFoundError:
        return None


def load_json(path):
    b = read_bytes(path)
    return None if b is None else json.loads(b)


async def mistake_undone(args, page, tab, server, i, demo):
    """Demonstration `i` taught with a mistaken first answer, then Undo: the memory file must be what it
    was before the demonstration. Returns what happened (the test checks it)."""
    await page.wait_phase(f"the page ready for demonstration {i} (the mistake)", "draw")
    before = load_json(args.memory)
    page.seen = await tab.evaluate("window.marionetteMessages.length")
    await page.draw(events_of(demo["points"], 1))
    answers, learned, mistaken = [], None, True
    while learned is None:
        for m in await page.messages(f"demonstration {i} with a mistake, after {answers}"):
            if m["type"] in ("guess", "ask_new", "ask_name"):
                # After a mistaken No to the right concept, a new one gets a wrong name too.
                a = await answer(page, demo, i, m, mistake=mistaken or m["type"] == "ask_name")
                answers.append(a + (" (mistake)" if mistaken else ""))
                mistaken = False
            elif m["type"] == "learned":
                learned = m["name"]
    after_mistake = load_json(args.memory)
    await page.wait_for("Undo enabled", "() => !document.getElementById('undo').disabled", None)
    await tab.click("#undo")
    undone = None
    while undone is None:
        for m in await page.messages(f"the undo of demonstration {i}"):
            if m["type"] == "undone":
                undone = m["demo"]
    await page.wait_phase("the page ready after the undo", "draw")
    after_undo = load_json(args.memory)
    print(f"demo {i} {demo['id']}: {answers} -> {learned}, undone", flush=True)
    return {"demo": i, "answers": answers, "learned": learned, "undone": undone,
            "changed_by_mistake": after_mistake != before, "restored": after_undo == before}


async def recall_mode(args, page, tab, demos):
    """Recall mode: the robot only recognises. Each of `demos` drawn once; the memory file and the
    recording must not change."""
    memory, record = read_bytes(args.memory), read_bytes(args.record) if args.record else None
    await tab.check("#recall")
    await page.wait_for("recall mode", "() => (window.marionetteMessages || []).filter(m => m.type === 'state')"
                        ".slice(-1).some(m => m.recall && m.phase === 'draw')", None)
    out = []
    for k, demo in enumerate(demos):
        page.seen = await tab.evaluate("window.marionetteMessages.length")
        await page.draw(events_of(demo["points"], 1))
        got = None
        while got is None:
            for m in await page.messages(f"recall of {demo['id']}"):
                if m["type"] == "recognised":
                    got = {"concept": demo["concept"], "recognised": m["name"], "performed": m["performed"]}
                elif m["type"] in ("guess", "ask_new", "ask_name"):
                    raise SessionFailed(f"in recall mode the page was asked to teach: {m}")
        out.append(got)
        await page.wait_for("the page ready in recall mode", "() => (window.marionetteMessages || [])"
                            ".filter(m => m.type === 'state').slice(-1).some(m => m.phase === 'draw')", None)
        print(f"recall {demo['id']} ({demo['concept']}): {got['recognised']}", flush=True)
    await tab.uncheck("#recall")
    return {"strokes": out, "memory_unchanged": read_bytes(args.memory) == memory,
            "recording_unchanged": read_bytes(args.record) == record if args.record else None}


async def teach_one(args, page, tab, server, i, demo, report, plan):
    """Draws demonstration `i` and answers until it is learned (killing and resuming the server as `plan`
    says from --kill-at on); returns the server that runs after it."""
    rate = 3 if (args.odd_rate and i % 2 == 1) else 1
    await page.wait_phase(f"the page ready for demonstration {i}", "draw")
    page.seen = await tab.evaluate("window.marionetteMessages.length")
    await page.draw(events_of(demo["points"], rate))
    entry = {"id": demo["id"], "rate": rate, "early": [], "answers": [], "settled": None,
             "pen_up_to_question_ms": None, "guesses": [], "performances": [], "babbling": []}
    # At --kill-at: "armed" until the first question, "after" once a No to it is journaled (the next
    # question came), then the kill; "resumed" after it.
    armed = (0 <= args.kill_at <= i and plan["arm"] is not None) or i == args.kill_after_answer
    kill = "armed" if armed else None
    while "learned" not in entry:
        for m in await page.messages(f"demonstration {i} ({demo['concept']}) after {entry['answers']}"):
            if m["type"] == "early":
                entry["early"].append([m["frames"], m["name"], m.get("margin")])
                entry["last_early_at"] = m["received_at"]
            elif m["type"] == "performing":
                if m["start"] or not entry["performances"]:
                    entry["performances"].append({"concept": m["concept"], "frames": []})
                entry["performances"][-1]["frames"] += m["frames"]
            elif m["type"] == "babbling":
                entry["babbling"].append({k: m[k] for k in (
                    "concept", "goals_done", "goals", "reached", "practised", "practice_rounds",
                    "robot_seconds", "done", "elapsed_s", "left_s")})
            elif m["type"] == "stroke" and kill != "resumed":
                entry["settled"] = m["settled"]
                # Where the time after pen-up goes (the page's clock): the stream's backlog (the last early
                # guess), the device's final ranking (the stroke comes back after it), then the search.
                ups = await tab.evaluate("window.marionettePenUps")
                if ups:
                    entry["pen_up_to_stroke_ms"] = m["received_at"] - ups[-1]
                    if "last_early_at" in entry:
                        entry["pen_up_to_last_early_ms"] = entry["last_early_at"] - ups[-1]
                # What the page shows under the stroke: the last early guess, its margin, the settle.
                entry["early_text"] = await tab.evaluate("document.getElementById('early').textContent")
            elif m["type"] in ("guess", "ask_new", "ask_name"):
                if m["type"] == "ask_new":
                    entry["asked_new"] = True
                if m["type"] == "guess":
                    entry["guesses"].append({"name": m["name"], "performed": m["performed"]})
                if kill == "resumed":
                    # The resumed session asks about this same demonstration, where it stopped.
                    if m["demo"] != entry["asked_demo"]:
                        raise SessionFailed(f"after --resume the page was asked about demonstration "
                                            f"{m['demo']}, not {entry['asked_demo']}: {m}")
                    entry["resumed_question"] = m["type"]
                    kill = None
                else:
                    # The session's index of this demonstration (an undone one keeps its own).
                    entry["asked_demo"] = m["demo"]
                    if entry["pen_up_to_question_ms"] is None:
                        # On the page's clock: from its pen-up handler to the question's arrival.
                        ups = await tab.evaluate("window.marionettePenUps")
                        if ups:
                            entry["pen_up_to_question_ms"] = m["received_at"] - ups[-1]
                if args.screenshot and i == args.screenshot_at and not entry["answers"]:
                    await asyncio.sleep(0.4)  # the performance half drawn
                    await tab.screenshot(path=args.screenshot)
                kill_now = kill == "after"
                first_no = (m["type"] == "guess" and m["name"] != demo["concept"]) or i == args.kill_after_answer
                if kill == "armed" and not first_no:
                    if plan["arm"] == "open":
                        kill_now = True  # a Yes or a name would end the demonstration: kill before it
                    else:
                        kill = None  # waiting for a demonstration whose first answer is No
                if not kill_now:
                    entry["answers"].append(await answer(page, demo, i, m))
                    if kill == "armed":
                        kill = "after"
                    continue
                server.send_signal(signal.SIGKILL)
                server.wait()
                entry["killed_after"] = list(entry["answers"])
                # After a kill with the question open, one more after a journaled No; then no more. A kill of
                # --kill-after-answer is its own and leaves that plan as it was.
                if i != args.kill_after_answer:
                    plan["arm"] = "no" if plan["arm"] == "open" and not entry["answers"] else None
                server, url = start_server(args, resume=True)
                page.server = server
                await tab.goto(url)
                page.seen = 0
                entry["resumed"] = True
                kill = "resumed"
                break
            elif m["type"] == "state" and kill == "resumed" and m["phase"] == "draw":
                raise SessionFailed(f"after --resume the session waits for a new stroke instead of going on "
                                    f"with demonstration {i}: {m}")
            elif m["type"] == "learned":
                entry["learned"] = m["name"]
            elif m["type"] == "notice":
                entry.setdefault("notices", []).append(m["text"])
    report["demos"].append(entry)
    print(f"demo {i} {demo['id']} ({demo['concept']}): {entry['answers']} -> {entry['learned']}, "
          f"{len(entry['early'])} early guesses, settled {entry['settled']}, "
          f"question after {entry['pen_up_to_question_ms'] or 0:.0f} ms"
          + (f", killed after {entry['killed_after']} and resumed" if entry.get("resumed") else ""),
          flush=True)
    return server


def main():
    a = argparse.ArgumentParser(description=__doc__)
    a.add_argument("--marionette", required=True)
    a.add_argument("--port", required=True)
    a.add_argument("--memory", required=True)
    a.add_argument("--record")
    a.add_argument("--demos", required=True)
    a.add_argument("--out", required=True)
    a.add_argument("--server-log", required=True)
    a.add_argument("--seed", type=int, default=1)
    a.add_argument("--subject", default="browser")
    a.add_argument("--report-every", type=int, default=4)
    a.add_argument("--odd-rate", action="store_true")
    a.add_argument("--kill-at", type=int, default=-1)
    a.add_argument("--kill-after-answer", type=int, default=-1,
                   help="kill the server once the first answer of demonstration K is journaled (the next "
                        "question came), and resume")
    a.add_argument("--reject", action="store_true", help="marionette web --reject")
    a.add_argument("--screenshot")
    a.add_argument("--screenshot-at", type=int, default=-1)
    a.add_argument("--undo-at", type=int, default=-1,
                   help="before demonstration K, teach it with a mistaken first answer and undo that")
    a.add_argument("--recall", type=int, default=0,
                   help="at the end, draw the first N demonstrations in recall mode")
    a.add_argument("--camera", help="hil-sim's camera socket (the server babbles and performs with it)")
    a.add_argument("--speed", type=float, default=1.0, help="hil-sim's --speed (with --camera)")
    a.add_argument("--chromium", default="/usr/bin/chromium")
    a.add_argument("--wait-s", type=float, default=60.0,
                   help="longest wait for the page to hear from the server (s)")
    args = a.parse_args()
    if "MARIONETTE_KEY" not in os.environ:
        sys.exit("MARIONETTE_KEY must name the device's key file")
    # SIGTERM (the test's time limit) ends the run through the finally blocks: the server is stopped.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit("browser_session.py: terminated"))
    try:
        asyncio.run(run(args))
    except SessionFailed as e:
        sys.exit(f"browser_session.py: {e}")


if __name__ == "__main__":
    main()
