"""Data: domain randomisation, excitation signals, dataset generation and files,
windowing, min-max normalisation and the train/test split by instance."""

from vcnode.data.generate import Dataset, DatasetError, GenerateConfig, generate_dataset, load_dataset, save_dataset
from vcnode.data.normalize import MinMaxNormalizer
from vcnode.data.split import split_dataset, split_instances
from vcnode.data.windows import CONTEXT, HORIZON, WINDOW, Windows, make_windows, window_index

__all__ = ["CONTEXT", "HORIZON", "WINDOW", "Dataset", "DatasetError", "GenerateConfig", "MinMaxNormalizer",
           "Windows", "generate_dataset", "load_dataset", "make_windows", "save_dataset", "split_dataset",
           "split_instances", "window_index"]
