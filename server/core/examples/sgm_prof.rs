use farsight_core::stereo::{SgmMatcher, SgmParams, rgb_to_grey};
use farsight_proto::Params;
fn grey(path: &str, size: Option<(u32, u32)>) -> (usize, usize, Vec<u8>) {
    let mut rgb = image::open(path).unwrap().to_rgb8();
    if let Some((w, h)) = size {
        rgb = image::imageops::resize(&rgb, w, h, image::imageops::FilterType::Triangle);
    }
    let mut out = Vec::new();
    rgb_to_grey(rgb.as_raw(), &mut out);
    (rgb.width() as usize, rgb.height() as usize, out)
}
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let md: u32 = args[1].parse().unwrap();
    let full = args.get(2).is_some();
    let size = if full { None } else { Some((640, 480)) };
    let k = "tests/fixtures/stereo/kitti2015/";
    let (w, h, l) = grey(&format!("{k}image_2/000000_10.png"), size);
    let (_, _, r) = grey(&format!("{k}image_3/000000_10.png"), size);
    let mut p = Params::default();
    p.set("max_disparity", &md.to_string()).unwrap();
    let sp = SgmParams::from_params(&p);
    let mut m = SgmMatcher::default();
    m.set_threads(1);
    let mut out = Vec::new();
    let mut ts = vec![];
    for _ in 0..60 {
        let t = std::time::Instant::now();
        m.compute(&sp, &l, &r, w, h, &mut out).unwrap();
        ts.push(t.elapsed().as_secs_f64() * 1e3);
    }
    ts.sort_by(f64::total_cmp);
    println!("{w}x{h}/{md}: median {:.2} ms min {:.2}", ts[30], ts[0]);
}
