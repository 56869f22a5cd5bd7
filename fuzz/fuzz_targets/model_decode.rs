//! The model decoder on arbitrary bytes: gene-core's `Model::from_blob_embedded` at the shape
//! the header names, and the C ABI's `gene_model_info_get`, must agree, never panic, and a blob
//! that loads must re-encode to the same header and payload (the format has one encoding).
//! Loading in place (`Model::load_blob_embedded`) into a model holding other weights must give
//! the same model, or the same error with the model unchanged; `Model::check_blob_embedded`
//! must refuse exactly what loading refuses.
//!
//! The first input byte picks the bytes: raw (0, 1), or a real trained blob with the rest of
//! the input XORed over it (2), each optionally with the CRC rewritten so mutations reach the
//! checks behind the checksum.
#![no_main]

use gene_core::kde::Bandwidth;
use gene_core::model::peek_header;
use gene_core::shape::{AtShape, dispatch};
use gene_core::{Model, Vae};
use gene_ffi::{gene_model_info, gene_model_info_get, gene_result};
use gene_fuzz::{check_code, fix_crc, seed_blob};
use libfuzzer_sys::fuzz_target;

/// Decode at the compiled shape, re-encode, and compare.
struct RoundTrip<'a>(&'a [u8]);

impl AtShape for RoundTrip<'_> {
    type Output = bool;
    fn at<const S: usize, const K: usize>(self) -> bool {
        let loaded = Model::<S, K, 32, 32>::from_blob_embedded(self.0);
        let checked = Model::<S, K, 32, 32>::check_blob_embedded(self.0);
        assert_eq!(
            checked,
            loaded
                .as_ref()
                .map(|(m, d)| (*d, m.bandwidth))
                .map_err(|e| *e),
            "check_blob_embedded and loading disagree"
        );
        // In place, into a model whose every value is something else.
        let params: Vec<f32> = (0..Vae::<S, K, 32, 32>::params_len(S))
            .map(|i| (i % 7) as f32 - 3.0)
            .collect();
        let mut in_place = Model::<S, K, 32, 32> {
            vae: Vae::from_embedded_params(S, &[2.0; S], &[3.0; S], &params).unwrap(),
            bandwidth: Bandwidth::new(0.75).unwrap(),
        };
        let before = in_place.clone();
        match (in_place.load_blob_embedded(self.0), &loaded) {
            (Ok(d), Ok((m, d2))) => assert_eq!((&in_place, d), (m, *d2), "in place differs"),
            (Err(e), Err(e2)) => {
                assert_eq!(e, *e2, "in place gives another error");
                assert_eq!(in_place, before, "a refused blob changed the model");
            }
            _ => panic!("loading in place and by value disagree"),
        }
        let Ok((model, state_dim)) = loaded else {
            return false;
        };
        let mut out = vec![0u8; model.blob_len_embedded(state_dim)];
        let n = model
            .to_blob_embedded(state_dim, &mut out)
            .expect("a loaded model re-encodes into its own blob length");
        let (a, b) = (
            peek_header(self.0).unwrap(),
            peek_header(&out[..n]).unwrap(),
        );
        assert_eq!(a, b, "header changed in a round trip");
        // Payloads (floats, then the CRC): the header's varints may be encoded longer in the
        // input than postcard writes them, so compare what follows each header.
        let tail = a.payload_len as usize;
        let (pa, pb) = (&self.0[self.0.len() - tail..], &out[n - tail..n]);
        assert_eq!(
            pa[..tail - 4],
            pb[..tail - 4],
            "payload changed in a round trip"
        );
        true
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    let mut blob = match mode % 3 {
        0 | 1 => rest.to_vec(),
        _ => {
            let (pick, rest) = rest.split_first().unwrap_or((&0, &[]));
            let mut b = seed_blob(*pick as usize).to_vec();
            for (x, m) in b.iter_mut().zip(rest) {
                *x ^= m;
            }
            b
        }
    };
    if mode & 0x80 != 0 {
        fix_crc(&mut blob);
    }
    let loaded = match peek_header(&blob) {
        Ok(h) => dispatch(
            h.state_dim as usize,
            h.latent_dim as usize,
            RoundTrip(&blob),
        )
        .unwrap_or(false),
        Err(_) => false,
    };
    let mut info = std::mem::MaybeUninit::<gene_model_info>::uninit();
    // SAFETY: `blob` holds `blob.len()` bytes; `info` is valid for a write.
    let code = unsafe { gene_model_info_get(blob.as_ptr(), blob.len(), info.as_mut_ptr()) };
    check_code(code, "gene_model_info_get");
    // Hidden sizes other than 32, 32 load in neither; otherwise the two loaders agree.
    assert_eq!(
        code == gene_result::Ok,
        loaded,
        "gene_model_info_get ({code:?}) and gene-core disagree on this blob"
    );
});
