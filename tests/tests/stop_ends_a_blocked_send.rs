//! A send on a lossless channel waits while its receiver's buffer is full (an actor whose
//! replay server holds inserts back); a stop request ends that wait with an error, so a role
//! blocked there still stops on SIGTERM. Without it, a signal ended the wait only when it
//! happened to interrupt one of its sleeps. Its own test binary: the stop flag is the
//! process's.

use std::sync::atomic::Ordering;
use std::sync::mpsc;
use std::time::{Duration, Instant};
use tests::{test_config, TestRun};
use transport::{Channel, Transport};

#[test]
fn a_stop_request_ends_a_send_blocked_on_a_full_receiver() {
    let run = TestRun::new("blocked-send", &test_config(1000));
    let transport = Transport::open(&run.name, "blocked").unwrap();
    let publisher = transport.f32_publisher(Channel::Batches, 4, 8).unwrap();
    let _subscriber = transport.f32_subscriber(Channel::Batches).unwrap(); // never receives
    let send = || {
        let sample = publisher.loan_slice_uninit(4).unwrap();
        sample.write_from_slice(&[1.0; 4]).send()
    };
    // The batches channel buffers 4 samples a subscriber: these fill it.
    for i in 0..4 {
        assert_eq!(send().unwrap(), 1, "sample {i}");
    }
    let stop = transport::role::shutdown_flag().unwrap();
    let (done, finished) = mpsc::channel::<()>();
    let stopper = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(300));
        stop.store(true, Ordering::Relaxed);
        if finished.recv_timeout(Duration::from_secs(20)).is_err() {
            eprintln!("the blocked send did not end within 20 s of the stop request");
            std::process::exit(1);
        }
    });
    let started = Instant::now();
    let result = send();
    let waited = started.elapsed();
    done.send(()).unwrap();
    stopper.join().unwrap();
    assert!(result.is_err(), "the blocked send reports that it gave up");
    assert!(
        waited >= Duration::from_millis(250),
        "it waited for the stop request: {waited:?}"
    );
}
