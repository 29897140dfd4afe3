//! The floor under one round: a ping-pong between two of our nodes (this process and a `pong`
//! child), Estimates messages of the five-player size on the round topics' QoS.

use std::time::{Duration, Instant};

use futures::StreamExt;
use nash_msgs::Estimates;

/// One side of the ping-pong: a node of its own in `/nash_bench` publishing on player
/// `speaks_as`'s estimates topic and hearing player `hears`'s.
struct Side {
    publisher: nash_msgs::ros2_client::Publisher<Estimates>,
    subscription: nash_msgs::ros2_client::Subscription<Estimates>,
    _node: nash_msgs::ros2_client::Node,
    _context: nash_msgs::ros2_client::Context,
}

impl Side {
    fn new(domain: u16, node: &str, speaks_as: usize, hears: usize) -> anyhow::Result<Side> {
        let context =
            nash_ros::dds::context(domain, &nash_ros::dds::Network::Loopback, &mut nash_ros::security::Security::Off)
                .map_err(anyhow::Error::msg)?;
        let names = nash_msgs::Names::new("/nash_bench").map_err(anyhow::Error::msg)?;
        let mut node = nash_ros::dds::new_node(&context, "/nash_bench", node).map_err(anyhow::Error::msg)?;
        let publisher = nash_ros::dds::publisher::<Estimates>(
            &mut node,
            &names.estimates(speaks_as)?,
            Estimates::type_name(),
            nash_msgs::Traffic::Round,
        )
        .map_err(anyhow::Error::msg)?;
        let subscription = nash_ros::dds::subscription::<Estimates>(
            &mut node,
            &names.estimates(hears)?,
            Estimates::type_name(),
            nash_msgs::Traffic::Round,
        )
        .map_err(anyhow::Error::msg)?;
        Ok(Side { publisher, subscription, _node: node, _context: context })
    }
}

/// Ping k: the size of a five-player round's estimates; the step `u64::MAX` with nothing in it
/// stops the pong.
fn ping_message(step: u64) -> Estimates {
    let stop = step == u64::MAX;
    Estimates {
        run_id: "bench".into(),
        player: 1,
        step,
        stage: 0,
        action: if stop { vec![] } else { vec![0.5; 2] },
        estimates: if stop { vec![] } else { vec![0.25; 10] },
        stamp: 0.0,
    }
}

/// Median, p10 and p90 round trip in µs of `count` pings to a `pong` child process.
pub fn ping_pong(domain: u16, count: usize, qos: nash_msgs::RoundReliability) -> anyhow::Result<(f64, f64, f64)> {
    nash_msgs::set_round_reliability(qos);
    let mut child = std::process::Command::new(std::env::current_exe()?)
        .args(["pong", "--domain-id", &domain.to_string()])
        .env(nash_harness::processes::LOCALHOST.0, nash_harness::processes::LOCALHOST.1)
        .env("NASH_ROUND_QOS", qos.env_value())
        .spawn()?;
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    let r = rt.block_on(async {
        let side = Side::new(domain, "ping", 1, 2)?;
        let mut stream = side.subscription.async_stream().boxed();
        let warm = 200;
        let mut rtts = Vec::with_capacity(count);
        let mut k: u64 = 0;
        let deadline = Instant::now() + Duration::from_secs(60);
        while rtts.len() < count {
            anyhow::ensure!(Instant::now() < deadline, "ping-pong did not finish within 60 s");
            let t0 = Instant::now();
            let _ = side.publisher.publish(ping_message(k));
            // Wait for the echo of k (at start-up, until the endpoints match, resend every 20 ms).
            loop {
                match tokio::time::timeout(Duration::from_millis(20), stream.next()).await {
                    Ok(Some(Ok((m, _)))) if m.step == k => break,
                    Ok(Some(_)) => continue,
                    Ok(None) => anyhow::bail!("pong stream ended"),
                    Err(_) => {
                        let _ = side.publisher.publish(ping_message(k));
                    }
                }
            }
            let dt = t0.elapsed().as_secs_f64() * 1e6;
            if k >= warm {
                rtts.push(dt);
            }
            k += 1;
        }
        let _ = side.publisher.publish(ping_message(u64::MAX));
        tokio::time::sleep(Duration::from_millis(100)).await;
        rtts.sort_by(|a, b| a.total_cmp(b));
        let q = |f: f64| rtts[((rtts.len() - 1) as f64 * f) as usize];
        Ok((q(0.5), q(0.1), q(0.9)))
    });
    let _ = child.kill();
    let _ = child.wait();
    r
}

/// Echoes every ping back until the stop message (step = u64::MAX) or 120 s.
pub fn pong(domain: u16) -> anyhow::Result<()> {
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    rt.block_on(async {
        let side = Side::new(domain, "pong", 2, 1)?;
        let mut stream = side.subscription.async_stream().boxed();
        let end = tokio::time::sleep(Duration::from_secs(120));
        tokio::pin!(end);
        loop {
            tokio::select! {
                _ = &mut end => break,
                m = stream.next() => match m {
                    Some(Ok((m, _))) if m.step == u64::MAX => break,
                    Some(Ok((mut m, _))) => { m.player = 2; let _ = side.publisher.publish(m); }
                    Some(Err(_)) => continue,
                    None => break,
                }
            }
        }
        Ok(())
    })
}
