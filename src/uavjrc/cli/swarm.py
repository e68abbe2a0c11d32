"""``uavjrc swarm``: run a method as a distributed system of agents (see docs/runtime.md).

Registered on the main command group by :mod:`uavjrc.cli`; it reuses that
module's error machinery (one line and exit status 2 for bad input, output
written atomically only after success).
"""

from __future__ import annotations

from typing import Any

import click

from ..core.errors import InputError
from .common import (
    CHANNEL_OPTION,
    SET_OPTION,
    _channel,
    _check_out,
    _load,
    _result_json,
    _write,
    check_options,
    split_settings,
)


def parse_events(values: tuple[str, ...], option: str) -> tuple[tuple[int, int], ...]:
    """Parse ``ID@ROUND`` items (e.g. ``3@10``) into (uav, round) pairs."""
    events = []
    for text in values:
        uav, sep, round_ = text.partition("@")
        if not sep or not uav.strip().isdigit() or not round_.strip().isdigit():
            raise InputError(f"expected ID@ROUND with non-negative integers, e.g. 3@10, got {text!r}", option)
        if int(round_) < 1:
            raise InputError(f"the round must be at least 1, got {text!r}", option)
        events.append((int(uav), int(round_)))
    return tuple(events)


def read_key() -> bytes:
    """The run's key from standard input: 64 hex digits (e.g. from ``openssl rand -hex 32``)."""
    text = click.get_text_stream("stdin").readline(200).strip()
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != 32:
        raise InputError("expected 64 hex digits (a 32-byte key) on standard input", "--key-stdin")
    return key


_NETWORK_FLAGS = {
    "loss": "--loss",
    "delay_ms": "--delay-ms",
    "jitter_ms": "--jitter-ms",
    "seed": "--seed",
    "round_timeout_s": "--round-timeout",
    "dead_after": "--dead-after",
    "transport": "--transport",
    "agents": "--agents",
}


@click.command("swarm")
@click.argument("path", type=str)
@click.option("--method", default="djrc", show_default=True, help="Distributed method (djrc or djrc+).")
@click.option("--processes", is_flag=True, help="One OS process per agent (default: asyncio tasks in one process).")
@click.option("--loss", type=float, default=0.0, show_default=True, help="Probability that a radio message is lost.")
@click.option("--delay-ms", type=float, default=0.0, show_default=True, help="Mean one-way radio delay [ms].")
@click.option("--jitter-ms", type=float, default=None, help="Delay jitter: uniform +- this [ms] (default delay/2).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the loss and delay generators.")
@click.option("--kill-uav", "kill", multiple=True, metavar="ID@ROUND", help="Stop UAV ID's agent at ROUND; repeatable.")
@click.option("--rejoin", multiple=True, metavar="ID@ROUND", help="Restart UAV ID's agent at ROUND; repeatable.")
@click.option("--round-timeout", "round_timeout_s", type=float, default=2.0, show_default=True, help="[s]")
@click.option("--dead-after", type=int, default=3, show_default=True, help="Rounds without report: UAV lost.")
@click.option("--no-resend", is_flag=True, help="Send each broadcast once per round (no re-sending).")
@click.option("--transport", type=click.Choice(["udp", "zenoh"]), default="udp", show_default=True, help="Carrier.")
@click.option("--listen", multiple=True, metavar="ENDPOINT", help="Zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447.")
@click.option("--connect", multiple=True, metavar="ENDPOINT", help="Zenoh endpoint of another machine's agents.")
@click.option(
    "--agents",
    type=click.Choice(["all", "fbs", "uavs"]),
    default="all",
    show_default=True,
    help="Agents run here: all, or the FBS and sensing service / the UAVs (the others on another machine).",
)
@click.option("--key-stdin", is_flag=True, help="Read the run's key (64 hex digits) from standard input.")
@CHANNEL_OPTION
@click.option("--out", type=click.Path(dir_okay=False), help="Result JSON (with a network section) to write.")
@SET_OPTION
def swarm_cmd(
    path: str,
    method: str,
    processes: bool,
    kill: tuple[str, ...],
    rejoin: tuple[str, ...],
    no_resend: bool,
    listen: tuple[str, ...],
    connect: tuple[str, ...],
    key_stdin: bool,
    channel: str | None,
    out: str | None,
    settings: tuple[str, ...],
    **network: Any,
) -> None:
    """Run METHOD with one agent per UAV and the FBS, over loopback UDP or Zenoh, with injected faults."""
    from ..runtime import adapter_class, parse_network, run_swarm, run_uav_agents

    params, options = split_settings(settings)
    model = _channel(channel) if channel else None  # default: the scenario's [channel]
    cls = adapter_class(method)
    _check_out(out, path)
    options.pop("progress", None)  # the runtime draws no bar; accepted as solve accepts it
    check_options(options, cls.Options, method)
    values = dict(network, processes=processes, resend=not no_resend, listen=listen, connect=connect)
    values["kill"], values["rejoin"] = parse_events(kill, "--kill-uav"), parse_events(rejoin, "--rejoin")
    try:
        net = parse_network(values)
    except InputError as exc:
        raise InputError(exc.problem, _NETWORK_FLAGS.get(exc.field or "", "--" + (exc.field or "network"))) from None
    key = read_key() if key_stdin else None
    sc = _load(path, params)
    if net.agents == "uavs":
        records = run_uav_agents(sc, method, key=key, network=net, channel=model, **options)  # type: ignore[arg-type]
        ended = sum(1 for r in records.values() if r and r.get("state"))
        rejected = sum(sum((r or {}).get("stats", {}).get("rejected", {}).values()) for r in records.values())
        click.echo(f"uav agents  {ended} of {len(records)} ended by the FBS's stop or by silence; {rejected} rejected")
        return
    result = run_swarm(sc, method, channel=model, network=net, key=key, **options)
    text = _result_json(result) if out else ""
    if out:
        _write(out, text)
    n = result.network
    click.echo(result.summary())
    click.echo(
        f"network     {n['rounds']} rounds, {n['messages_sent']} messages sent, {n['messages_lost']} lost, "
        f"{n['messages_late']} late, {n['messages_rejected']} rejected, {n['wall_s']:.2f} s; "
        f"UAVs lost {[e['uav'] for e in n.get('uavs_lost', [])]}, "
        f"rejoined {[e['uav'] for e in n.get('uavs_rejoined', [])]}"
    )
