// Writes the first words and normals of rollout k's stream, and the word at offset `advance`
// reached through pcg_advance, for the parity tests against mppi-core.

@group(0) @binding(0) var<storage, read> probe_in: array<u32>;
@group(0) @binding(1) var<storage, read_write> probe_words: array<u32>;
@group(0) @binding(2) var<storage, read_write> probe_normals: array<f32>;
@group(0) @binding(3) var<storage, read_write> probe_advanced: array<u32>;

@compute @workgroup_size(64)
fn probe(@builtin(global_invocation_id) gid: vec3<u32>) {
    let k = gid.x;
    let base = vec2<u32>(probe_in[0], probe_in[1]);
    let rollouts = probe_in[2];
    let n_words = probe_in[3];
    let n_normals = probe_in[4];
    let advance = probe_in[5];
    if (k >= rollouts) {
        return;
    }
    var g = rollout_pcg(base, k);
    for (var i = 0u; i < n_words; i++) {
        probe_words[k * n_words + i] = pcg_next(&g);
    }
    var s = normals_new(base, k);
    for (var i = 0u; i < n_normals; i++) {
        probe_normals[k * n_normals + i] = normal_next(&s);
    }
    var h = rollout_pcg(base, k);
    pcg_advance(&h, advance);
    probe_advanced[k] = pcg_next(&h);
}
