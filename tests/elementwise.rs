//! Element-wise kernels and the any-alignment channel concat against the CPU reference.

mod common;
use common::*;
use drnet_wgpu::gpu::run;
use drnet_wgpu::gpu::Chans;
use drnet_wgpu::ops::elementwise::{self as ew, Binary, Unary};
use drnet_wgpu::reference::elementwise as r;
use drnet_wgpu::Shape;

fn data(seed: u64, s: Shape) -> Vec<f32> {
    uniform(&mut rng(seed), s.numel()).into_iter().map(|v| 4.0 * v).collect()
}

/// Records an op writing into the given output.
type MakeOp<'a> = Box<dyn Fn(&drnet_wgpu::Tensor) -> drnet_wgpu::gpu::Op + 'a>;

#[test]
fn unary_and_binary_ops_on_whole_tensors() {
    let g = gpu();
    for (i, s) in [Shape::map(3, 7, 13), Shape::map(1, 9, 11), Shape::new(6, 3, 5, 9), Shape::map(8, 17, 23)].into_iter().enumerate() {
        let (a, b) = (data(10 + i as u64, s), data(20 + i as u64, s));
        let (ta, tb) = (upload(s, &a, "a"), upload(s, &b, "b"));
        let cases: Vec<(&str, MakeOp, Vec<f32>)> = vec![
            ("copy", Box::new(|o| ew::unary(g, Unary::Copy, (&ta).into(), o.into()).unwrap()), a.clone()),
            ("relu", Box::new(|o| ew::relu(g, (&ta).into(), o.into()).unwrap()), r::relu(&a)),
            ("sigmoid", Box::new(|o| ew::sigmoid(g, (&ta).into(), o.into()).unwrap()), r::sigmoid(&a)),
            ("add", Box::new(|o| ew::add(g, (&ta).into(), (&tb).into(), o.into()).unwrap()), r::add(&a, &b)),
            ("absdiff", Box::new(|o| ew::abs_diff(g, (&ta).into(), (&tb).into(), o.into()).unwrap()), r::abs_diff(&a, &b)),
            ("add_relu", Box::new(|o| ew::binary(g, Binary::AddRelu, (&ta).into(), (&tb).into(), o.into()).unwrap()), r::add_relu(&a, &b)),
        ];
        for (name, make, want) in cases {
            let out = poisoned(s, "out");
            run(g, &[&make(&out)]).unwrap();
            assert_close(&format!("{name} {s}"), &out.read(g).unwrap(), &want, 1e-5);
            // padding lanes of the last group are written as 0
            if s.c % 4 != 0 {
                let t = out.read_texels(g).unwrap();
                let last = ((s.c4() - 1) * s.d * s.h * s.w) as usize;
                assert!(t[last..].iter().all(|v| v[(s.c % 4) as usize..].iter().all(|&x| x == 0.0)), "{name}: padding lanes not zero");
            }
        }
    }
}

#[test]
fn unaligned_channel_inputs() {
    // a = channels 1..4 of a 6-ch tensor, b = channels 3..6 of another: both unaligned
    let g = gpu();
    let s6 = Shape::map(6, 9, 14);
    let (x, y) = (data(30, s6), data(31, s6));
    let (tx, ty) = (upload(s6, &x, "x"), upload(s6, &y, "y"));
    let s3 = s6.with_c(3);
    let a = r::channels(&x, s6, 1, 3);
    let b = r::channels(&y, s6, 3, 3);
    let out = poisoned(s3, "out");
    let op = ew::abs_diff(g, Chans::new(&tx, 1, 3).unwrap(), Chans::new(&ty, 3, 3).unwrap(), (&out).into()).unwrap();
    run(g, &[&op]).unwrap();
    assert_close("absdiff unaligned", &out.read(g).unwrap(), &r::abs_diff(&a, &b), 1e-5);
    // 5 channels from channel 1 of a 6-ch tensor: the second group's read clamps its layer
    let s5 = s6.with_c(5);
    let out = poisoned(s5, "out5");
    run(g, &[&ew::unary(g, Unary::Copy, Chans::new(&tx, 1, 5).unwrap(), (&out).into()).unwrap()]).unwrap();
    assert_close("copy 1..6", &out.read(g).unwrap(), &r::channels(&x, s6, 1, 5), 1e-5);
}

#[test]
fn refinement_output() {
    // DL = channel 0 of a 2-ch d3, residual and logit = channels 0 and 1 of a 2-ch conv output
    let g = gpu();
    let s2 = Shape::map(2, 11, 19);
    let (d3, y) = (data(40, s2), data(41, s2));
    let (td3, ty) = (upload(s2, &d3, "d3"), upload(s2, &y, "y"));
    let s1 = s2.with_c(1);
    let dref = poisoned(s1, "dref");
    let occ = poisoned(s1, "occ");
    let op = ew::refine_output(
        g,
        Chans::channel(&td3, 0).unwrap(),
        Chans::channel(&ty, 0).unwrap(),
        Chans::channel(&ty, 1).unwrap(),
        (&dref).into(),
        (&occ).into(),
    )
    .unwrap();
    run(g, &[&op]).unwrap();
    let want_dref = r::add_relu(&r::channels(&d3, s2, 0, 1), &r::channels(&y, s2, 0, 1));
    assert_close("dref", &dref.read(g).unwrap(), &want_dref, 1e-5);
    assert_close("occlusion", &occ.read(g).unwrap(), &r::sigmoid(&r::channels(&y, s2, 1, 1)), 1e-5);
    // hand values: sigmoid(0) = 0.5, max(0, 1 + -3) = 0
    let t1 = upload(s1, &vec![1.0; s1.numel()], "one");
    let t3 = upload(s1, &vec![-3.0; s1.numel()], "m3");
    let t0 = upload(s1, &vec![0.0; s1.numel()], "zero");
    let op = ew::refine_output(g, (&t1).into(), (&t3).into(), (&t0).into(), (&dref).into(), (&occ).into()).unwrap();
    run(g, &[&op]).unwrap();
    assert!(dref.read(g).unwrap().iter().all(|&v| v == 0.0));
    assert!(occ.read(g).unwrap().iter().all(|&v| v == 0.5));
}

#[test]
fn concat_any_alignment() {
    let g = gpu();
    let (h, w) = (10, 13);
    // the refinement's concats: [Ep (3), IL (3)] -> 6 and [Eg (1), DL = channel 0 of d3] -> 2
    let s3 = Shape::map(3, h, w);
    let (ep, il) = (data(50, s3), data(51, s3));
    let (tep, til) = (upload(s3, &ep, "ep"), upload(s3, &il, "il"));
    let out6 = poisoned(Shape::map(6, h, w), "cat6");
    run(g, &[&ew::concat(g, &[(&tep).into(), (&til).into()], (&out6).into()).unwrap()]).unwrap();
    assert_close("3+3", &out6.read(g).unwrap(), &r::concat(&[&ep, &il]), 1e-5);

    let s1 = Shape::map(1, h, w);
    let s2 = Shape::map(2, h, w);
    let (eg, d3) = (data(52, s1), data(53, s2));
    let (teg, td3) = (upload(s1, &eg, "eg"), upload(s2, &d3, "d3"));
    let out2 = poisoned(s2, "cat2");
    run(g, &[&ew::concat(g, &[(&teg).into(), Chans::channel(&td3, 0).unwrap()], (&out2).into()).unwrap()]).unwrap();
    assert_close("1+1", &out2.read(g).unwrap(), &r::concat(&[&eg, &r::channels(&d3, s2, 0, 1)]), 1e-5);

    // five parts from three tensors, into channels 4..17 of a 17-ch tensor, 3D
    let s = Shape::new(7, 3, 5, 6);
    let (a, b) = (data(54, s), data(55, s));
    let s9 = s.with_c(9);
    let c = data(56, s9);
    let (ta, tb, tc) = (upload(s, &a, "a"), upload(s, &b, "b"), upload(s9, &c, "c"));
    let parts = [
        Chans::new(&ta, 2, 3).unwrap(),
        Chans::new(&tc, 5, 4).unwrap(),
        Chans::new(&tb, 0, 1).unwrap(),
        Chans::new(&ta, 0, 2).unwrap(),
        Chans::new(&tc, 0, 3).unwrap(),
    ];
    let big = poisoned(s.with_c(17), "big");
    run(g, &[&ew::concat(g, &parts, big.slice(4, 13).unwrap()).unwrap()]).unwrap();
    let want = r::concat(&[
        &r::channels(&a, s, 2, 3),
        &r::channels(&c, s9, 5, 4),
        &r::channels(&b, s, 0, 1),
        &r::channels(&a, s, 0, 2),
        &r::channels(&c, s9, 0, 3),
    ]);
    let got = big.read(g).unwrap();
    let plane = (s.d * s.h * s.w) as usize;
    assert_close("5 parts", &got[4 * plane..], &want, 1e-5);
    assert!(got[..4 * plane].iter().all(|v| v.is_nan()), "wrote outside its slice");
}

#[test]
fn rejects_bad_arguments() {
    let g = gpu();
    let s = Shape::map(6, 4, 5);
    let t = upload(s, &vec![1.0; s.numel()], "t");
    let o = poisoned(s, "o");
    // in place
    assert!(ew::relu(g, (&t).into(), (&t).into()).is_err());
    // shape mismatch
    assert!(ew::relu(g, Chans::new(&t, 0, 3).unwrap(), (&o).into()).is_err());
    // concat channel total
    assert!(ew::concat(g, &[Chans::new(&t, 0, 3).unwrap()], (&o).into()).is_err());
    // an output of 3 channels that does not end at its tensor's end would zero channel 3
    let o8 = poisoned(Shape::map(8, 4, 5), "o8");
    assert!(ew::relu(g, Chans::new(&t, 0, 3).unwrap(), o8.slice(0, 3).unwrap()).is_err());
    assert!(Chans::new(&t, 4, 3).is_err());
}
