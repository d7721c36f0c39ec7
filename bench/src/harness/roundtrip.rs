//! State → command exchange: the runtime against bare iceoryx2, Unix-socket, UDP and Zenoh ping-pongs.

use super::*;

impl Bench {
    pub(super) fn roundtrip(&mut self) -> Result<()> {
        let secs = self.seconds(5.0, 30.0);
        let exchanges = (secs * 1000.0) as u64;
        let plant_core = default_core();
        let controller_core = default_controller_cores(3)[0];
        let transports = Transport::ALL;
        let pb = self.bar(3 + transports.len() as u64, "roundtrip");
        let mut base = Vec::new();
        for t in transports {
            pb.set_message(format!("roundtrip: {t} ping-pong"));
            base.push((t, self.ping_pong(t, plant_core, controller_core, exchanges)?));
            pb.inc(1);
        }
        pb.set_message("roundtrip: the runtime (3 robots)");
        let run =
            self.rt_run("roundtrip-runtime", &["paper-trapezoid".into(), "--duration".into(), secs.to_string()])?;
        let runtime = run.histogram("round_trip")?;
        let first = run.histogram("round_trip_first")?;
        pb.inc(1);
        pb.set_message("roundtrip: the runtime over Zenoh, mutual TLS (3 robots)");
        let zenoh_args =
            ["paper-trapezoid".into(), "--duration".into(), secs.to_string(), "--transport".into(), "zenoh".into()];
        let zrun = self.rt_run("roundtrip-runtime-zenoh", &zenoh_args)?;
        let zruntime = zrun.histogram("round_trip")?;
        let zfirst = zrun.histogram("round_trip_first")?;
        pb.inc(1);
        pb.set_message("roundtrip: the runtime over Zenoh, plain TCP (--insecure, 3 robots)");
        let tcp_args: Vec<String> = zenoh_args.iter().cloned().chain(["--insecure".to_string()]).collect();
        let trun = self.rt_run("roundtrip-runtime-zenoh-tcp", &tcp_args)?;
        let truntime = trun.histogram("round_trip")?;
        pb.finish_and_clear();
        let names: Vec<String> = base.iter().map(|(t, _)| format!("{t} ping-pong, publish → reply")).collect();
        let mut named: Vec<(&str, &LatencyHistogram)> = Vec::new();
        for ((_, r), n) in base.iter().zip(&names) {
            named.push((n.as_str(), &r.publish_to_reply));
        }
        named.push(("runtime, robot 1 (woken first)", &first));
        named.push(("runtime, all 3 robots", &runtime));
        named.push(("runtime, Zenoh TLS, robot 1", &zfirst));
        named.push(("runtime, Zenoh TLS, all 3 robots", &zruntime));
        named.push(("runtime, Zenoh TCP (--insecure), all 3", &truntime));
        let table = rows(&named);
        print_table(
            &format!("roundtrip: {} B request, {} B reply, plant side on core {plant_core} (FIFO 80), controller side on core {controller_core} (FIFO 79), {secs} s", std::mem::size_of::<cotransport_runtime::RobotSample>(), std::mem::size_of::<cotransport_runtime::RobotCommand>()),
            &table,
            self.common.quiet,
        );
        let full: Vec<(String, &LatencyHistogram)> =
            base.iter().map(|(t, r)| (format!("{t} ping-pong, full round trip"), &r.round_trip)).collect();
        let full_rows = rows(&full.iter().map(|(n, h)| (n.as_str(), *h)).collect::<Vec<_>>());
        print_table("roundtrip: the baselines' full round trip (reply received back)", &full_rows, self.common.quiet);
        let [g1, g1_all, g2] = self.roundtrip_goals(&first, &runtime, &base);
        let rt99 = runtime.percentiles().p99;
        println_unless_quiet!(self.common.quiet,
            "  (the runtime's robots share the plant's core: each tick robot k also waits for the k − 1 woken before it)"
        );
        let z99 = zruntime.percentiles().p99;
        let zen99 = base[3].1.publish_to_reply.percentiles().p99;
        println_unless_quiet!(
            self.common.quiet,
            "  over Zenoh (bridged in the plant, mutual TLS on loopback): round trip p99 {z99:.1} µs, {:.1}× the runtime on iceoryx2, {:.2}× the bare Zenoh ping-pong (plain TCP); {} late commands against {} on iceoryx2",
            z99 / rt99.max(1e-9),
            z99 / zen99.max(1e-9),
            zrun.summary.late_commands,
            run.summary.late_commands
        );
        let (tls, tcp) = (zruntime.percentiles(), truntime.percentiles());
        println_unless_quiet!(
            self.common.quiet,
            "  what TLS costs: round trip p50 {:.1} against {:.1} µs over plain TCP ({:.2}×), p99 {:.1} against {:.1} µs ({:.2}×); {} late commands against {}",
            tls.p50,
            tcp.p50,
            tls.p50 / tcp.p50.max(1e-9),
            tls.p99,
            tcp.p99,
            tls.p99 / tcp.p99.max(1e-9),
            zrun.summary.late_commands,
            trun.summary.late_commands
        );
        self.hlog("roundtrip", secs, &named)?;
        let plot = self.percentile_plot("roundtrip.png", "State publish → command send (1 kHz)", &named)?;
        let timeouts: Vec<Value> = base
            .iter()
            .map(|(t, r)| json!({ "transport": t.to_string(), "timeouts": r.timeouts, "exchanges": r.exchanges }))
            .collect();
        self.save(
            "roundtrip",
            json!({ "seconds": secs, "plant_core": plant_core, "controller_core": controller_core, "rows": table, "full_round_trip": full_rows, "baseline_timeouts": timeouts, "runtime_late_commands": run.summary.late_commands, "zenoh_runtime_late_commands": zrun.summary.late_commands, "zenoh_tcp_runtime_late_commands": trun.summary.late_commands, "goals": [g1, g1_all, g2], "plot": plot, "run": run.dir, "zenoh_run": zrun.dir, "zenoh_tcp_run": trun.dir }),
        );
        Ok(())
    }

    /// The round trip's goals: robot 1's p99 within 1.2 × the bare iceoryx2 ping-pong's, all
    /// three robots' too, and robot 1's below both socket baselines'.
    fn roundtrip_goals(
        &mut self,
        first: &LatencyHistogram,
        runtime: &LatencyHistogram,
        base: &[(Transport, PingResult)],
    ) -> [Value; 3] {
        let rt99 = runtime.percentiles().p99;
        let first99 = first.percentiles().p99;
        let iox99 = base[0].1.publish_to_reply.percentiles().p99;
        let uds99 = base[1].1.publish_to_reply.percentiles().p99;
        let udp99 = base[2].1.publish_to_reply.percentiles().p99;
        let g1 = self.goal(
            "runtime p99 (robot 1, one exchange like the ping-pong) ≤ 1.2 × bare iceoryx2 ping-pong's",
            first99 <= 1.2 * iox99,
            format!("{first99:.1} µs vs {iox99:.1} µs ({:.2}×)", first99 / iox99),
        );
        let g1_all = self.goal(
            "runtime p99 (all 3 robots, queued on one core) ≤ 1.2 × bare iceoryx2 ping-pong's",
            rt99 <= 1.2 * iox99,
            format!("{rt99:.1} µs vs {iox99:.1} µs ({:.2}×)", rt99 / iox99),
        );
        let g2 = self.goal(
            "runtime p99 (robot 1) below the socket baselines'",
            first99 < uds99 && first99 < udp99,
            format!("{first99:.1} µs vs Unix socket {uds99:.1} µs, UDP {udp99:.1} µs"),
        );
        [g1, g1_all, g2]
    }

    /// One bare ping-pong over `t`: the pong on the controllers' core (FIFO 79), the ping on the
    /// plant's (FIFO 80), `exchanges` at 1 kHz; the ping's result.
    fn ping_pong(&self, t: Transport, plant_core: usize, controller_core: usize, exchanges: u64) -> Result<PingResult> {
        let endpoint = format!("bp{}", cotransport_runtime::Domain::unique().id().replace('-', ""));
        let endpoint = endpoint[..endpoint.len().min(12)].to_string();
        let pong = self.peer(&[
            "pong".into(),
            "--transport".into(),
            t.to_string(),
            "--endpoint".into(),
            endpoint.clone(),
            "--core".into(),
            controller_core.to_string(),
            "--priority".into(),
            "79".into(),
        ])?;
        let ping = self.peer(&[
            "ping".into(),
            "--transport".into(),
            t.to_string(),
            "--endpoint".into(),
            endpoint.clone(),
            "--core".into(),
            plant_core.to_string(),
            "--priority".into(),
            "80".into(),
            "--exchanges".into(),
            exchanges.to_string(),
        ])?;
        let r = PingResult::from_json(Self::peer_output(ping, &format!("{t} ping"))?.trim())?;
        Self::peer_output(pong, &format!("{t} pong"))?;
        Ok(r)
    }
}
