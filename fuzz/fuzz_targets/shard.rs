//! `--shard` values (`I/N`, `env`, `env/N` with any environment): parsed or refused,
//! and a shard that parses is within its count.
#![no_main]

use harness::campaign::Shard;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    // The flag's value, then after a newline the values of the environment variables.
    let (flag, env) = text.split_once('\n').unwrap_or((text, ""));
    let values: Vec<&str> = env.split('\n').collect();
    let var = |name: &str| {
        let i = name.bytes().map(usize::from).sum::<usize>() % values.len().max(1);
        values.get(i).map(|v| v.to_string())
    };
    if let Ok(shard) = Shard::parse(flag, var) {
        assert!(shard.index < shard.count, "{flag:?} gave {shard:?}");
    }
});
