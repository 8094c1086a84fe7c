//! The multichannel room impulse response shared by the audio stages: one equally long channel
//! per microphone, in array channel order, at one sample rate. Sample 0 is the time reference the
//! producer documents (the emission time after swept-sine deconvolution). Reading WAV files and
//! choosing the time reference live elsewhere.

/// Why a set of channels is not a usable impulse response.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RirError {
    #[error("the sample rate must be positive")]
    ZeroSampleRate,
    #[error("there are no channels")]
    NoChannels,
    #[error("channel {channel} has {len} samples, channel 0 has {expected}")]
    ChannelLengths { channel: usize, len: usize, expected: usize },
    #[error("channel {channel} sample {index} is not a finite number")]
    NotFinite { channel: usize, index: usize },
}

/// Impulse responses of one loudspeaker position at every microphone of an array.
#[derive(Debug, Clone, PartialEq)]
pub struct Rir {
    pub sample_rate_hz: u32,
    /// `channels[mic][sample]`, all the same length.
    pub channels: Vec<Vec<f64>>,
}

impl Rir {
    /// Checks that the rate is positive, there is at least one channel, all channels are equally
    /// long and every sample is finite.
    ///
    /// # Errors
    /// The first [`RirError`] found, naming the channel and sample.
    ///
    /// # Example
    /// ```
    /// use avrecon::core::audio::rir::{Rir, RirError};
    /// let rir = Rir::new(48_000, vec![vec![0.0, 1.0], vec![1.0, 0.0]])?;
    /// assert_eq!((rir.channel_count(), rir.len()), (2, 2));
    /// assert!(Rir::new(48_000, vec![vec![f64::NAN]]).is_err());
    /// # Ok::<(), RirError>(())
    /// ```
    pub fn new(sample_rate_hz: u32, channels: Vec<Vec<f64>>) -> Result<Self, RirError> {
        if sample_rate_hz == 0 {
            return Err(RirError::ZeroSampleRate);
        }
        check_channels(&channels)?;
        Ok(Self { sample_rate_hz, channels })
    }

    pub fn channel_count(&self) -> usize {
        self.channels.len()
    }

    /// Samples per channel.
    pub fn len(&self) -> usize {
        self.channels.first().map_or(0, Vec::len)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn duration_s(&self) -> f64 {
        self.len() as f64 / f64::from(self.sample_rate_hz)
    }
}

/// At least one channel, all as long as the first, every sample finite.
///
/// # Errors
/// [`RirError::NoChannels`], [`RirError::ChannelLengths`] or [`RirError::NotFinite`].
pub fn check_channels(channels: &[Vec<f64>]) -> Result<(), RirError> {
    let expected = channels.first().ok_or(RirError::NoChannels)?.len();
    for (channel, c) in channels.iter().enumerate() {
        if c.len() != expected {
            return Err(RirError::ChannelLengths { channel, len: c.len(), expected });
        }
        if let Some(index) = c.iter().position(|v| !v.is_finite()) {
            return Err(RirError::NotFinite { channel, index });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_ragged_empty_and_non_finite_channels() {
        assert_eq!(Rir::new(0, vec![vec![0.0]]), Err(RirError::ZeroSampleRate));
        assert_eq!(Rir::new(8_000, vec![]), Err(RirError::NoChannels));
        assert_eq!(
            Rir::new(8_000, vec![vec![0.0; 3], vec![0.0; 2]]),
            Err(RirError::ChannelLengths { channel: 1, len: 2, expected: 3 })
        );
        assert_eq!(
            Rir::new(8_000, vec![vec![0.0; 3], vec![0.0, f64::INFINITY, 0.0]]),
            Err(RirError::NotFinite { channel: 1, index: 1 })
        );
        let ok = Rir::new(8_000, vec![vec![0.0; 4000]; 2]).expect("valid");
        assert!((ok.duration_s() - 0.5).abs() < 1e-12);
    }
}
