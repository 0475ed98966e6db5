//! Round trips through real iceoryx2 shared memory and every validation failure.

use std::time::Duration;

use super::*;

fn sample_layout() -> Layout {
    Layout::new(
        "test",
        &[
            TensorSpec::f32(TensorName::Points, &[3, 3]),
            TensorSpec::u32(TensorName::Patch, &[5]),
            TensorSpec::f64(TensorName::Transform, &[4, 4]),
        ],
    )
    .unwrap()
}

/// A header + payload built in ordinary memory, the way a publisher builds it in shared memory.
fn local_message() -> (MsgHeader, Vec<Block64>) {
    let layout = sample_layout();
    let mut blocks = vec![Block64::default(); layout.blocks()];
    {
        let mut w = TensorWriter::new(&mut blocks, &layout);
        w.write(0, &[1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]);
        w.u32_mut(1).copy_from_slice(&[0, 1, 2, 3, 4]);
        w.f64_mut(2).fill(0.5);
    }
    let mut header = MsgHeader {
        sender_stage: StageId::Pose as u32,
        pair_id: 7,
        ..Default::default()
    };
    write_table(&mut header, &layout);
    (header, blocks)
}

fn parse_err(header: &MsgHeader, blocks: &[Block64]) -> MsgError {
    MsgView::parse("chan", header, blocks_as_bytes(blocks)).unwrap_err()
}

#[test]
fn a_well_formed_message_parses_and_views_in_place() {
    let (header, blocks) = local_message();
    let view = MsgView::parse("chan", &header, blocks_as_bytes(&blocks)).unwrap();
    assert_eq!(view.sender, StageId::Pose);
    let pts = view.points(TensorName::Points, 0).unwrap();
    assert_eq!(pts[2], [7.0, 8.0, 9.0]);
    assert_eq!(
        pts.as_ptr() as usize,
        blocks.as_ptr() as usize,
        "a view, not a copy"
    );
    assert_eq!(
        view.u32(TensorName::Patch, 0, &[Some(5)]).unwrap().0,
        &[0, 1, 2, 3, 4]
    );
    assert!(matches!(
        view.points(TensorName::SrcPoints, 0),
        Err(MsgError::Missing { .. })
    ));
    let wrong = view.f32(TensorName::Patch, 0, &[None]).unwrap_err();
    assert!(wrong.to_string().contains("expected F32"), "{wrong}");
}

#[test]
fn every_malformed_table_is_rejected_with_channel_and_tensor() {
    let (good, blocks) = local_message();
    type Damage = Box<dyn Fn(&mut MsgHeader)>;
    let cases: Vec<(&str, Damage)> = vec![
        ("magic", Box::new(|h| h.magic = 1)),
        ("unknown kind", Box::new(|h| h.kind = 99)),
        ("unknown sender", Box::new(|h| h.sender_stage = 77)),
        (
            "tensors, at most",
            Box::new(|h| h.n_tensors = MAX_TENSORS as u32 + 1),
        ),
        ("unknown tensor name", Box::new(|h| h.tensors[1].name = 999)),
        ("unknown dtype", Box::new(|h| h.tensors[1].dtype = 42)),
        ("dims, need", Box::new(|h| h.tensors[0].ndim = 0)),
        ("table says", Box::new(|h| h.tensors[0].byte_len = 40)),
        (
            "not 64-byte aligned",
            Box::new(|h| h.tensors[1].offset = 72),
        ),
        (
            "beyond payload",
            Box::new(|h| h.tensors[2].offset = 64 * 64),
        ),
        (
            "beyond payload",
            Box::new(|h| h.tensors[2].offset = u64::MAX - 63),
        ),
        ("overlaps", Box::new(|h| h.tensors[1].offset = 0)),
        (
            "duplicate",
            Box::new(|h| {
                h.tensors[1] = h.tensors[0];
                h.tensors[1].offset = 64;
            }),
        ),
    ];
    for (want, corrupt) in cases {
        let mut h = good;
        corrupt(&mut h);
        let err = parse_err(&h, &blocks).to_string();
        assert!(err.contains(want) && err.contains("chan"), "{want}: {err}");
    }
}

#[test]
fn non_finite_floats_are_rejected_where_the_name_requires_it() {
    let (header, mut blocks) = local_message();
    blocks_as_bytes_mut(&mut blocks)[4..8].copy_from_slice(&f32::NAN.to_ne_bytes());
    let err = parse_err(&header, &blocks).to_string();
    assert!(
        err.contains("Points[0]") && err.contains("non-finite value at element 1"),
        "{err}"
    );
}

#[test]
fn round_trip_through_shared_memory_with_a_wake_up() {
    let id = format!("t{}", std::process::id());
    {
        let node = IpcNode::new(&id, "test").unwrap();
        let qos = Qos::default();
        let sub = node.subscriber("roundtrip", &qos).unwrap();
        let publ = node.publisher("roundtrip", &qos).unwrap();
        // a message larger than the first segment: the publisher's segment grows
        let n = 50_000;
        let layout =
            Layout::new("roundtrip", &[TensorSpec::f32(TensorName::Points, &[n, 3])]).unwrap();
        let mut out = publ.loan(layout).unwrap();
        out.header_mut().pair_id = 3;
        out.header_mut().sender_stage = StageId::Source as u32;
        out.writer()
            .f32_mut(0)
            .iter_mut()
            .enumerate()
            .for_each(|(i, v)| *v = i as f32);
        assert_eq!(publ.send(out).unwrap(), 1);
        let inbox = Inbox::new().unwrap();
        assert_eq!(
            inbox.wait(&[&sub], Duration::from_secs(5)).unwrap(),
            Wake::Ready
        );
        let msg = sub.receive().unwrap().expect("one sample");
        let view = msg.view().unwrap();
        assert_eq!(view.header.pair_id, 3);
        let pts = view.points(TensorName::Points, 0).unwrap();
        assert_eq!(pts.len(), n);
        assert_eq!(
            pts[n - 1],
            [(3 * n - 3) as f32, (3 * n - 2) as f32, (3 * n - 1) as f32]
        );
        assert!(sub.receive().unwrap().is_none());
    }
    remove_pipeline_files(&id);
    let prefix = format!("d3f_{id}_");
    let left: Vec<_> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}
